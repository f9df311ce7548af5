<!--
  Franka Emika Panda (FR3-era franka_description kinematics) with a RealSense-D435-like wrist colour camera.

  Load it through rotenv.sim.robot.panda_spec(): the meshdir below is a placeholder that panda_spec()
  replaces with the franka_description STL folder shipped by gymnasium-robotics
  (gymnasium_robotics/envs/assets/kitchen_franka/franka_assets/meshes). Loading this file directly with
  mujoco.MjSpec.from_file works too if you then set `spec.meshdir` yourself before compiling.

  Sources of the numbers (see also README.md beside this file):
  [K] franka_description panda_arm.xacro / URDF (frankaemika/franka_ros): joint origins and the
      rpy link rotations, joint limits, flange at z 0.107 and hand rpy (0 0 -pi/4), finger joint at
      z 0.0584 and finger travel 0..0.04 m. Every joint axis is the local z. Reproduced from knowledge;
      the same frames are used by mujoco_menagerie franka_emika_panda/panda.xml. In MuJoCo quaternions
      (w x y z): rpy (-pi/2,0,0) = "0.7071068 -0.7071068 0 0", rpy (pi/2,0,0) = "0.7071068 0.7071068 0 0",
      rpy (0,0,-pi/4) = "0.9238795 0 0 -0.3826834".
  [L] Franka "Robot and interface specifications" (also quoted in the comments of gymnasium-robotics'
      franka_assets/chain.xml + actuator.xml): torque limits 87 N m (joints 1-4) and 12 N m (5-7).
  [M] Link masses: gymnasium-robotics franka_assets/chain.xml (from vikashplus/franka); inertia tensors are
      computed by MuJoCo from the collision meshes with those masses (no identified inertials are shipped).
  [G] Servo stiffness, armature and implicitfast integrator: mujoco_menagerie franka_emika_panda/panda.xml
      (kp 4500/4500/3500/3500/2000/2000/2000, armature 0.1), reproduced from knowledge. Its kv = kp/10 is
      NOT kept: with these mesh-derived inertias (joint-space inertia at the ready pose, armature included:
      0.52 1.47 0.97 0.92 0.14 0.14 0.10 kg m^2) a force-limited servo with kv > 2 I / timestep
      (about 100-140 for joints 5-7) chatters at the Nyquist rate under implicitfast once its force
      saturates (seen: joint 7 stuck oscillating at +-12 N m). kv = 200 (joints 1-4) and 50 (5-7) give a
      damping ratio of about 1.2-2 (critical kv = 2 sqrt(kp I): 96 163 117 114 33 33 29) with a factor
      >= 2 of margin to that bound.
  [C] Camera: Intel RealSense D435 colour stream at 640x480 has fx ~ fy ~ 614 px, i.e. a vertical field of
      view of 2*atan(240/614) = 42.7 deg (a D435's colour intrinsics); fovy="42.5"
      (MuJoCo then renders fy = 240/tan(21.25 deg) = 617.2 px). Body 90 x 25 x 25 mm (D435 datasheet).
      Mount: on the hand's +x face, optical centre (0.05, -0.0325, 0.04) m in the hand
      frame, optical axis = hand +z (approach), image up = hand +x.
-->
<mujoco model="panda_d435">
  <compiler angle="radian" meshdir="@FRANKA_MESH_DIR@" autolimits="true"/>

  <!-- [G] implicitfast integrates the servos' velocity feedback (kv) implicitly: the light distal links
       with armature 0.1 would need a much smaller timestep under plain Euler. -->
  <option integrator="implicitfast"/>

  <default>
    <default class="panda">
      <!-- [K] all joint axes are the local z. [G] armature 0.1; small passive damping. -->
      <joint axis="0 0 1" armature="0.1" damping="1"/>
      <!-- [L] torque limits of joints 1-4; joints 5-7 override below. -->
      <position forcerange="-87 87"/>
      <default class="panda_visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" mass="0" material="panda_white"/>
      </default>
      <default class="panda_collision">
        <geom type="mesh" group="3" contype="1" conaffinity="1" rgba="0.5 0.6 0.7 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="panda_white" rgba="0.92 0.92 0.92 1" specular="0.3" shininess="0.4"/>
    <material name="panda_dark" rgba="0.22 0.22 0.24 1" specular="0.3" shininess="0.4"/>
    <material name="d435_grey" rgba="0.35 0.36 0.38 1" specular="0.2"/>
    <material name="d435_glass" rgba="0.03 0.03 0.04 1" specular="0.8" shininess="0.8"/>
    <!-- franka_description meshes as shipped by gymnasium-robotics (link frames = URDF link frames). -->
    <mesh name="link0_v" file="visual/link0.stl"/>
    <mesh name="link1_v" file="visual/link1.stl"/>
    <mesh name="link2_v" file="visual/link2.stl"/>
    <mesh name="link3_v" file="visual/link3.stl"/>
    <mesh name="link4_v" file="visual/link4.stl"/>
    <mesh name="link5_v" file="visual/link5.stl"/>
    <mesh name="link6_v" file="visual/link6.stl"/>
    <mesh name="link7_v" file="visual/link7.stl"/>
    <mesh name="hand_v" file="visual/hand.stl"/>
    <mesh name="finger_v" file="visual/finger.stl"/>
    <mesh name="link0_c" file="collision/link0.stl"/>
    <mesh name="link1_c" file="collision/link1.stl"/>
    <mesh name="link2_c" file="collision/link2.stl"/>
    <mesh name="link3_c" file="collision/link3.stl"/>
    <mesh name="link4_c" file="collision/link4.stl"/>
    <mesh name="link5_c" file="collision/link5.stl"/>
    <mesh name="link6_c" file="collision/link6.stl"/>
    <mesh name="link7_c" file="collision/link7.stl"/>
    <mesh name="hand_c" file="collision/hand.stl"/>
    <mesh name="finger_c" file="collision/finger.stl"/>
  </asset>

  <worldbody>
    <!-- Robot base at the world origin. gravcomp="1" on every robot body: it must be in the XML (set on
         the compiled model it has no effect). Masses [M] on the collision geoms. -->
    <body name="panda_link0" childclass="panda" gravcomp="1">
      <geom class="panda_visual" mesh="link0_v"/>
      <geom class="panda_collision" mesh="link0_c" mass="2.91242"/>
      <!-- [K] joint1: xyz (0 0 0.333), rpy (0 0 0) -->
      <body name="panda_link1" pos="0 0 0.333" gravcomp="1">
        <joint name="panda_joint1" range="-2.8973 2.8973"/>
        <geom class="panda_visual" mesh="link1_v"/>
        <geom class="panda_collision" mesh="link1_c" mass="2.7063"/>
        <!-- [K] joint2: xyz (0 0 0), rpy (-pi/2 0 0) -->
        <body name="panda_link2" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
          <joint name="panda_joint2" range="-1.7628 1.7628"/>
          <geom class="panda_visual" mesh="link2_v"/>
          <geom class="panda_collision" mesh="link2_c" mass="2.73046"/>
          <!-- [K] joint3: xyz (0 -0.316 0), rpy (pi/2 0 0) -->
          <body name="panda_link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
            <joint name="panda_joint3" range="-2.8973 2.8973"/>
            <geom class="panda_visual" mesh="link3_v"/>
            <geom class="panda_collision" mesh="link3_c" mass="2.04104"/>
            <!-- [K] joint4: xyz (0.0825 0 0), rpy (pi/2 0 0) -->
            <body name="panda_link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
              <joint name="panda_joint4" range="-3.0718 -0.0698"/>
              <geom class="panda_visual" mesh="link4_v"/>
              <geom class="panda_collision" mesh="link4_c" mass="2.08129"/>
              <!-- [K] joint5: xyz (-0.0825 0.384 0), rpy (-pi/2 0 0) -->
              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
                <joint name="panda_joint5" range="-2.8973 2.8973"/>
                <geom class="panda_visual" mesh="link5_v"/>
                <geom class="panda_collision" mesh="link5_c" mass="3.00049"/>
                <!-- [K] joint6: xyz (0 0 0), rpy (pi/2 0 0) -->
                <body name="panda_link6" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                  <joint name="panda_joint6" range="-0.0175 3.7525"/>
                  <geom class="panda_visual" mesh="link6_v"/>
                  <geom class="panda_collision" mesh="link6_c" mass="1.3235"/>
                  <!-- [K] joint7: xyz (0.088 0 0), rpy (pi/2 0 0) -->
                  <body name="panda_link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                    <joint name="panda_joint7" range="-2.8973 2.8973"/>
                    <geom class="panda_visual" mesh="link7_v" material="panda_dark"/>
                    <geom class="panda_collision" mesh="link7_c" mass="0.2"/>
                    <!-- [K] panda_link8 = flange: xyz (0 0 0.107), no rotation. -->
                    <site name="panda_flange" pos="0 0 0.107" size="0.005" group="4"/>
                    <!-- [K] panda_hand_joint: flange + rpy (0 0 -pi/4) -->
                    <body name="panda_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <geom class="panda_visual" mesh="hand_v"/>
                      <geom class="panda_collision" mesh="hand_c" mass="0.81909"/>
                      <!-- [K] panda_hand_tcp: z 0.1034 from the hand frame (between the fingertips). -->
                      <site name="panda_tcp" pos="0 0 0.1034" size="0.005" group="4"/>

                      <!-- [C] D435 wrist camera. Hand frame: z = approach, y = finger travel, x = the flat
                           side faces. MuJoCo camera axes in the hand frame: x_mj = hand +y (image right),
                           y_mj = hand +x (image up), z_mj = hand -z (looks along hand +z). -->
                      <camera name="wrist_d435" pos="0.05 -0.0325 0.04" xyaxes="0 1 0 1 0 0"
                              fovy="42.5" resolution="640 480"/>
                      <!-- Same frame as the camera (MuJoCo camera convention: looks along -z, y up) for
                           mj_jacSite IK. -->
                      <site name="wrist_d435_site" pos="0.05 -0.0325 0.04" xyaxes="0 1 0 1 0 0"
                            size="0.004" group="4" rgba="1 0 0 1"/>
                      <!-- [C] Camera body, 90 (hand y) x 25 (hand x) x 25 (hand z) mm, centred on the hand in
                           y, its front face 1 mm behind the optical centre so it never enters the view;
                           plus a bracket to the hand's +x face (x = 0.0315, mesh bounds). Visual only. -->
                      <geom name="d435_body" type="box" size="0.0125 0.045 0.0125" pos="0.05 0 0.0265"
                            contype="0" conaffinity="0" group="2" mass="0" material="d435_grey"/>
                      <geom name="d435_lens" type="cylinder" size="0.005 0.0005" pos="0.05 -0.0325 0.0385"
                            contype="0" conaffinity="0" group="2" mass="0" material="d435_glass"/>
                      <geom name="d435_bracket" type="box" size="0.0032 0.02 0.0125" pos="0.0345 0 0.0265"
                            contype="0" conaffinity="0" group="2" mass="0" material="panda_dark"/>

                      <!-- [K] Fingers fixed fully open: finger joints at z 0.0584, travel 0.04 m each along
                           +y (left) / -y (right, rotated pi about z). No joints: they are welded open. -->
                      <body name="panda_leftfinger" pos="0 0.04 0.0584" gravcomp="1">
                        <geom class="panda_visual" mesh="finger_v" material="panda_dark"/>
                        <geom class="panda_collision" mesh="finger_c" mass="0.0927059"/>
                      </body>
                      <body name="panda_rightfinger" pos="0 -0.04 0.0584" quat="0 0 0 1" gravcomp="1">
                        <geom class="panda_visual" mesh="finger_v" material="panda_dark"/>
                        <geom class="panda_collision" mesh="finger_c" mass="0.0927059"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Joint-space position servos. ctrlrange = joint range [K]; kp [G]; kv see [G]; forcerange [L]. -->
    <position name="panda_servo1" class="panda" joint="panda_joint1" ctrlrange="-2.8973 2.8973" kp="4500" kv="200"/>
    <position name="panda_servo2" class="panda" joint="panda_joint2" ctrlrange="-1.7628 1.7628" kp="4500" kv="200"/>
    <position name="panda_servo3" class="panda" joint="panda_joint3" ctrlrange="-2.8973 2.8973" kp="3500" kv="200"/>
    <position name="panda_servo4" class="panda" joint="panda_joint4" ctrlrange="-3.0718 -0.0698" kp="3500" kv="200"/>
    <position name="panda_servo5" class="panda" joint="panda_joint5" ctrlrange="-2.8973 2.8973" kp="2000" kv="50" forcerange="-12 12"/>
    <position name="panda_servo6" class="panda" joint="panda_joint6" ctrlrange="-0.0175 3.7525" kp="2000" kv="50" forcerange="-12 12"/>
    <position name="panda_servo7" class="panda" joint="panda_joint7" ctrlrange="-2.8973 2.8973" kp="2000" kv="50" forcerange="-12 12"/>
  </actuator>

  <keyframe>
    <!-- franka_ros / libfranka "ready" pose: (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4). MuJoCo pads a keyframe
         with qpos0 for degrees of freedom the scene adds later. -->
    <key name="ready" qpos="0 -0.7853982 0 -2.3561945 0 1.5707963 0.7853982"
         ctrl="0 -0.7853982 0 -2.3561945 0 1.5707963 0.7853982"/>
  </keyframe>
</mujoco>
