"""Gravity cues: the gravity direction GAR uses in each view, one registered family.

A cue is built once per pipeline (``gravity=NAME``, ``gravity_kwargs={...}``) and called once per view with
the view's :class:`~rotenv.observation.Observation` (its point map set) and its
:class:`~rotenv.observation.Privileged` truth; it returns the (3,) unit gravity in the view's camera frame
(OpenCV axes), or raises (:class:`~rotenv.errors.ModelError`, ``ValueError``) when the view has no estimate:
GAR is then skipped for the view and the reason kept. Registered in :data:`rotenv.registry.GRAVITY_CUES`:

* ``gt`` (:class:`~rotenv.gravity.cues.TrueGravity`) -- the truth: in simulation ``g_a = R_a g_0``; on frames
  the camera pose and the folder's world gravity;
* ``imu`` (:class:`~rotenv.gravity.cues.MeasuredGravity`) -- the gravity the camera measured itself
  (``observation.measured_gravity_cam``, e.g. a recording's IMU);
* ``plane`` (:class:`~rotenv.gravity.plane.PlaneGravity`) -- minus the normal of the supporting plane of the
  point map.

A cue declares what it ``needs`` (``"truth"``, ``"measured"`` or ``"point_map"``); the env checks before the
first view that its view source provides it.
"""
