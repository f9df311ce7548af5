"""Geometric masks (rotenv.segment.geometric) on two real sensor frames (tests/data/real_rgbd): the objects a
person sees on the table are found (precision / recall against a hand annotation), no mask crosses a depth
edge, the masks do not depend on the RANSAC seed, and the plane chosen is the hand-fitted table."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import REAL_RGBD, REAL_RGBD_UNITS, hand_table_gravity, real_rgbd_reference
from rotenv import so3
from rotenv.io.rgbd_folder import FolderImportConfig, rgbd_folder_frames
from rotenv.segment.geometric import GeometricMaskConfig, geometric_masks

pytestmark = pytest.mark.slow  # a few seconds per frame and seed

#: measured (default settings): graspnet_kinect recall 1.00 precision 0.90 (9 of 9 objects, 10 masks);
#: tum_desk recall 0.69 precision 0.69 (9 of 13, 13 masks: a Kinect v1 at 2.4 m, whose depth noise there
#: (~1 cm) merges or splits thin bottles next to the partition; the touching toy plane and red toy are one)
BOUNDS = {"graspnet_kinect": (1.0, 0.85), "tum_desk": (0.6, 0.5)}


def _frame(name):
    unit = REAL_RGBD_UNITS[name]
    _, _, _, frames = rgbd_folder_frames(REAL_RGBD / name, FolderImportConfig(depth_unit_m=unit))
    return next(frames)


@pytest.fixture(scope="module")
def frames():
    return {name: _frame(name) for name in REAL_RGBD_UNITS}


@pytest.fixture(scope="module")
def masks(frames):
    return {name: geometric_masks(fr.depth_m, fr.K) for name, fr in frames.items()}


def match(instance: np.ndarray, objects: list[dict]) -> tuple[int, int]:
    """(reference objects found, masks that are one of them): a mask is object o when at least 70 % of its
    pixels and its centroid lie in o's box; each mask is one object at most, each object one mask."""
    used, found = set(), 0
    for o in objects:
        u0, v0, u1, v1 = o["box"]
        for k in range(1, int(instance.max()) + 1):
            if k in used:
                continue
            v, u = np.nonzero(instance == k)
            inside = np.mean((u >= u0) & (u <= u1) & (v >= v0) & (v <= v1))
            if inside >= 0.7 and u0 <= u.mean() <= u1 and v0 <= v.mean() <= v1:
                used.add(k)
                found += 1
                break
    return found, len(used)


@pytest.mark.parametrize("name", list(REAL_RGBD_UNITS))
def test_the_masks_are_the_objects_a_person_sees(masks, name):
    ref = real_rgbd_reference()[name]
    inst = masks[name].instance
    found, right = match(inst, ref)
    recall, precision = found / len(ref), right / max(int(inst.max()), 1)
    print(f"{name}: recall {recall:.2f} ({found}/{len(ref)}), precision {precision:.2f} ({right}/{int(inst.max())})")
    lo_recall, lo_precision = BOUNDS[name]
    assert recall >= lo_recall and precision >= lo_precision, (recall, precision)


@pytest.mark.parametrize("name", list(REAL_RGBD_UNITS))
def test_no_mask_crosses_a_depth_edge(frames, masks, name):
    """Within a mask, 4-neighbours differ in depth by no more than a surface tilted 75 deg from the line of
    sight allows plus three sigmas of both pixels' noise (the documented edge rule, recomputed here)."""
    fr, inst = frames[name], masks[name].instance
    z, f = fr.depth_m.astype(np.float64), 0.5 * (fr.K[0, 0] + fr.K[1, 1])
    worst = 0.0
    for a, b, la, lb in ((z[:, 1:], z[:, :-1], inst[:, 1:], inst[:, :-1]), (z[1:], z[:-1], inst[1:], inst[:-1])):
        same = (la == lb) & (la > 0)
        near, far = np.minimum(a, b)[same], np.maximum(a, b)[same]
        allowed = near / f * np.tan(np.radians(75.0)) + 3 * np.sqrt(2) * (0.001 + 0.0015 * far ** 2)
        assert (near > 0).all()
        worst = max(worst, float(np.max((far - near) / allowed)))
    assert worst <= 1.0, worst


@pytest.mark.parametrize("name", list(REAL_RGBD_UNITS))
def test_the_masks_do_not_depend_on_the_seed(frames, masks, name):
    """The same masks (count, order) for other RANSAC seeds, each within IoU 0.85 of seed 0's (measured min
    over seeds 1..5: 0.997 and 0.937)."""
    fr, base = frames[name], masks[name].instance
    for seed in (1, 2):
        other = geometric_masks(fr.depth_m, fr.K, GeometricMaskConfig(seed=seed)).instance
        assert other.max() == base.max(), seed
        for k in range(1, int(base.max()) + 1):
            a, b = base == k, other == k
            assert (a & b).sum() / (a | b).sum() >= 0.85, (seed, k)


@pytest.mark.parametrize("name", list(REAL_RGBD_UNITS))
def test_the_plane_is_the_hand_fitted_table(frames, masks, name):
    """The supporting plane is the table (not the floor, a partition or a robot's base plate): its down is
    within 3 deg of the plane fitted to hand-picked bare-table pixels (measured 1.3 and 1.9 deg)."""
    fr = frames[name]
    g_hand, rms = hand_table_gravity(fr.depth_m, fr.K, name)
    assert rms < 0.012  # a bare table: measured rms 1.8 mm (0.45 m) and 6.2 mm (2.2 m, Kinect v1)
    assert so3.vector_angle_deg(masks[name].plane.gravity_cam, g_hand) < 3.0
