"""scripts/gar_stability.py's pieces (the sweep itself is a measurement, run by hand: docs/metrics.md)."""
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotenv.pipeline.gar import GARConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
try:
    import gar_stability as gs
finally:
    sys.path.pop(0)


def test_study_views_are_the_single_axis_sweeps_without_the_reference():
    views = gs.study_views(step=10)
    assert len(views) == 6 + 4 + 4 and (0.0, 0.0, 0.0) not in views
    assert all(sum(a != 0 for a in v) == 1 for v in views)
    assert max(abs(v[0]) for v in views) == 30 and max(abs(v[1]) for v in views) == 20


def test_truth_rotation_error_is_modulo_the_declared_symmetry():
    R = Rotation.random(random_state=0).as_matrix()
    half_turn = R @ np.diag([-1.0, -1.0, 1.0])
    any_turn = R @ Rotation.from_euler("z", 1.234).as_matrix()
    assert gs.truth_rot_deg(half_turn, R, "z2") == pytest.approx(0.0, abs=1e-6)
    assert gs.truth_rot_deg(half_turn, R, "none") == pytest.approx(180.0, abs=1e-6)
    assert gs.truth_rot_deg(any_turn, R, "axial_z") == pytest.approx(0.0, abs=1e-6)


def test_variants_change_only_what_they_name():
    seen = []

    def solver(R, t, s, C, Y, g, config):
        seen.append((R, t, s, C, Y, g, config))
        return type("Res", (), {"R": R})()

    rng = np.random.default_rng(0)
    args = (Rotation.random(random_state=1).as_matrix(), rng.normal(size=3), 0.1234567891,
            rng.normal(size=(5, 3)), rng.normal(size=(7, 3)), np.array([0.0, 0.6, 0.8]), GARConfig())
    gs.GarCall(solver, "f32")(*args)
    gs.GarCall(solver, "n2048")(*args)
    rounded, resized = seen
    for a, b in zip(args[:6], rounded[:6]):
        assert np.array_equal(np.asarray(b), np.asarray(a, dtype=np.float32).astype(np.float64))
    assert rounded[6] == args[6]
    assert resized[6] == dataclasses.replace(args[6], n_points=2048)
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(args[:6], resized[:6]))


def test_compare_reports_the_worst_object():
    base = {(0, (10.0, 0.0, 0.0), i): {m: float(i) for m in gs.METRICS} for i in range(4)}
    other = {k: {m: v + (0.5 if k[2] == 2 else 0.0) for m, v in r.items()} for k, r in base.items()}
    ch = gs.compare(base, other)["gar_icp_c_deg"]
    assert ch["max"] == 0.5 and ch["median"] == 0.0 and ch["worst"][2] == 2
