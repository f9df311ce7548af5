"""ICP-C and Rot_can do not count a turn about a solid of revolution's axis, and count every other rotation.

The two views carry the same canonical samples here, as they do in the env for a reconstructor that returns
one mesh for both views (oracle, prior_bias): that is the case in which plain point-to-point ICP can undo such
a turn exactly and would count it. Expected values come from the construction (the turn, the tilt of the axis),
and which kinds are solids of revolution from the object set's own symmetry labels.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from helpers import axis_action, make_env
from rotenv.camera import R_rot_ref_from_action
from rotenv.metrics.canonical import revolution_axes, rot_can_deg
from rotenv.metrics.layout import angle_modulo_revolution_deg, icp_c_deg, to_reference_frame
from rotenv.metrics.pointcloud import sample_surface
from rotenv.sim import objects as O
from rotenv.sim.shapes import OBJECT_KINDS

AXIAL_KINDS = ("can", "bowl", "bottle", "cup")
ASYMMETRIC_KINDS = ("mug", "wedge", "l_block", "box", "book", "example_drill")
#: a placement of the reference view's layout (canonical -> camera), 35 deg about a generic axis
R0 = Rotation.from_rotvec(np.radians(35.0) * np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])).as_matrix()
T0 = np.array([0.05, -0.02, 0.6])
#: the known camera motion between the views, undone before the comparison
R_CAM = R_rot_ref_from_action(np.radians([-20.0, 8.0, 5.0]))
#: exact ICP on paired samples leaves ~1e-13 deg (measured on these cases: <= 5e-14 for the solids of
#: revolution, <= 1.3e-12 for the others)
EXACT_DEG = 1e-10


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float) / np.linalg.norm(axis)).as_matrix()


def _asset(kind: str, seed: int) -> O.ObjectAsset:
    return O.sample_object(kind, np.random.default_rng(seed))


def _views(asset: O.ObjectAsset, E_canon: np.ndarray, n: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X_ref, X_rot_in_ref, C): the same canonical samples C placed by the reference layout ``R0`` and by a
    rotated-view layout that is off by ``E_canon`` in the canonical frame, seen by the moved camera and brought
    back to the reference frame."""
    C = sample_surface(asset.canonical_mesh, n, seed=3)
    s = asset.scale_m
    X_ref = s * C @ R0.T + T0
    X_rot = (s * C @ (R0 @ E_canon).T + T0) @ R_CAM.T  # what the rotated camera's reconstruction holds
    return X_ref, to_reference_frame(X_rot, R_CAM), C


def _axes_cam(asset: O.ObjectAsset, R_layout: np.ndarray = R0) -> np.ndarray:
    return R_layout[:, list(revolution_axes(asset.canonical_mesh))].T


@pytest.mark.parametrize("kind", sorted(OBJECT_KINDS) + ["book", "example_drill"])
def test_revolution_axes_agree_with_the_object_set_labels(kind: str) -> None:
    for seed in range(4):
        a = _asset(kind, seed)
        assert revolution_axes(a.canonical_mesh) == ((2,) if a.symmetry == "axial_z" else ()), (kind, seed)


def test_revolution_axes_of_analytic_shapes() -> None:
    assert revolution_axes(trimesh.creation.icosphere(subdivisions=3, radius=0.5)) == (0, 1, 2)
    lying = trimesh.creation.cylinder(radius=0.2, height=1.0, sections=48)
    lying.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # axis along X
    assert revolution_axes(lying) == (0,)
    assert revolution_axes(trimesh.creation.box((0.5, 0.5, 1.0))) == ()  # a square section: quarter turns only
    with pytest.raises(ValueError):
        revolution_axes(lying, tol=0.0)


@pytest.mark.parametrize("kind", AXIAL_KINDS)
def test_icp_c_does_not_count_a_turn_about_the_axis(kind: str) -> None:
    for seed in (0, 1):
        a = _asset(kind, seed)
        for turn in (5.0, 12.0, 20.0, 30.0, 45.0):
            X_ref, X_back, _ = _views(a, _rot([0, 0, 1], turn))
            assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) < EXACT_DEG, (kind, seed, turn)
        # what the fix is about: the same paired clouds without the symmetry give the turn exactly
        X_ref, X_back, _ = _views(a, _rot([0, 0, 1], 8.0))
        assert icp_c_deg(X_ref, X_back) == pytest.approx(8.0, abs=EXACT_DEG)


@pytest.mark.parametrize("kind", AXIAL_KINDS)
def test_icp_c_counts_the_tilt_of_the_axis(kind: str) -> None:
    a = _asset(kind, 2)
    for turn, tilt_axis, tilt in ((0.0, [1, 0, 0], 10.0), (25.0, [0.3, 1, 0], 6.0), (-15.0, [1, -1, 0], 14.0)):
        X_ref, X_back, _ = _views(a, _rot(tilt_axis, tilt) @ _rot([0, 0, 1], turn))
        assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(tilt, abs=EXACT_DEG)
    # prior_bias-like: the rotated view follows half of a 20 deg camera roll; only the axis' tilt counts
    w = 0.5 * Rotation.from_matrix(R_CAM).as_rotvec()
    E_cam = Rotation.from_rotvec(-w).as_matrix()  # error in the reference camera frame
    u = R0[:, 2]
    expected = np.degrees(np.arccos(np.clip(u @ (E_cam @ u), -1.0, 1.0)))
    X_ref, X_back, _ = _views(a, R0.T @ E_cam @ R0)
    assert expected > 2.0
    assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(expected, abs=EXACT_DEG)


@pytest.mark.parametrize("kind", ASYMMETRIC_KINDS)
def test_icp_c_counts_the_same_turn_of_an_asymmetric_object(kind: str) -> None:
    a = _asset(kind, 0)
    assert revolution_axes(a.canonical_mesh) == ()
    for turn in (5.0, 12.0, 20.0):
        X_ref, X_back, _ = _views(a, _rot([0, 0, 1], turn))
        assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(turn, abs=EXACT_DEG), turn


def test_rot_can_does_not_count_a_turn_of_a_canonical_solid_of_revolution() -> None:
    cup, mug = _asset("cup", 0), _asset("mug", 0)
    for asset, counts in ((cup, False), (mug, True)):
        C = sample_surface(asset.canonical_mesh, 300, seed=4)
        axes = np.eye(3)[list(revolution_axes(asset.canonical_mesh))]
        for turn in (6.0, 18.0):
            C_rot = C @ _rot([0, 0, 1], turn).T  # a model whose canonical mesh turned about its up axis
            assert rot_can_deg(C, C_rot, symmetry_axes=axes) == pytest.approx(turn if counts else 0.0, abs=EXACT_DEG)
        C_tilt = C @ _rot([1, 0, 0], 7.0).T
        assert rot_can_deg(C, C_tilt, symmetry_axes=axes) == pytest.approx(7.0, abs=EXACT_DEG)


def test_a_sphere_shows_no_rotation() -> None:
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    C = sample_surface(ball, 300, seed=1)
    X_ref = 0.1 * C @ R0.T + T0
    X_rot = 0.1 * C @ (R0 @ _rot([1, 2, 3], 8.0)).T + T0
    axes = R0[:, list(revolution_axes(ball))].T
    assert icp_c_deg(X_ref, X_rot, symmetry_axes=axes) == 0.0
    assert icp_c_deg(X_ref, X_rot) == pytest.approx(8.0, abs=EXACT_DEG)  # paired samples: plain ICP sees it


def test_angle_modulo_revolution_analytic() -> None:
    u = np.array([0.0, 0.6, 0.8])
    w = np.array([1.0, 0.0, 0.0])  # perpendicular to u
    for turn in (-170.0, -30.0, 0.0, 1e-5, 45.0, 179.0):
        assert angle_modulo_revolution_deg(_rot(u, turn), u) == pytest.approx(0.0, abs=1e-9)
        for tilt in (1e-7, 3.0, 60.0, 179.9):
            for R in (_rot(w, tilt) @ _rot(u, turn), _rot(u, turn) @ _rot(w, tilt)):
                assert angle_modulo_revolution_deg(R, 5.0 * u) == pytest.approx(tilt, rel=1e-9, abs=1e-12)
    R = _rot([1, 2, 3], 33.0)
    assert angle_modulo_revolution_deg(R) == pytest.approx(33.0, abs=1e-9)
    assert angle_modulo_revolution_deg(R, np.zeros((0, 3))) == pytest.approx(33.0, abs=1e-9)
    assert angle_modulo_revolution_deg(R, np.array([u, w])) == 0.0
    for bad in (np.zeros(3), np.array([u, 2 * u]), np.array([[np.nan, 0, 1]]), np.ones((2, 2))):
        with pytest.raises(ValueError):
            angle_modulo_revolution_deg(R, bad)


# ------------------------------------------------------------------ env level

def _env_tilt_deg(E) -> float:
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross([0.0, 0.0, 1.0], E[:, 2])), E[2, 2])))


def test_prior_bias_gar_icp_c_ignores_turns_about_the_axis_of_revolution():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=True)
    _, info0 = env.reset(seed=0)
    _, _, _, _, info = env.step(axis_action("roll", -20.0))
    env.close()
    R_a = R_rot_ref_from_action(info["camera_rotation_rad"])
    turned = 0
    for i in np.flatnonzero(info["valid"]):
        for key, R0, Ra in (("icp_c_deg", info0["layout_R"][i], info["layout_R"][i]),
                            ("gar_icp_c_deg", info0["gar_R"][i], info["gar_R"][i])):
            E = R0.T @ R_a.T @ Ra  # the rotated view's error in the canonical frame (same mesh in both views)
            whole = float(np.degrees(Rotation.from_matrix(E).magnitude()))
            axial = info["object_symmetry"][i] == "axial_z"
            expected = _env_tilt_deg(E) if axial else whole
            assert info[key][i] == pytest.approx(expected, abs=1e-9), (info["object_kinds"][i], key)
            turned += int(axial and key == "gar_icp_c_deg" and whole - expected > 3.0)
    assert turned == 3  # the case this is about: GAR turned the can, cup and bottle by 3.6-9.5 deg about their axes
