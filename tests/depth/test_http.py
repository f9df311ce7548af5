"""rotenv.depth.http: a depth source served over real HTTP on 127.0.0.1 draws the in-process noise, is
recorded as aligned when it aligns, and a server that is down marks every object."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import axis_action, free_port, make_env, same_info

#: slow: episodes through an HTTP depth server
pytestmark = pytest.mark.slow


def test_served_sensor_depth_draws_the_same_noise(served):
    srv = served("depth", "sensor")
    e1, e2 = make_env(depth="sensor", num_objects=4), make_env(depth="http", depth_kwargs={"url": srv.url}, num_objects=4)
    try:
        _, i1 = e1.reset(seed=2)
        _, i2 = e2.reset(seed=2)
        same_info(i1, i2)
        for a in (axis_action("yaw", 8), axis_action("pitch", -6)):
            o1, r1, *_, i1 = e1.step(a)
            o2, r2, *_, i2 = e2.step(a)
            np.testing.assert_array_equal(o1["depth"], o2["depth"])  # the view's rng state travelled
            assert r1 == r2
            same_info(i1, i2)
        assert e2.pipeline.depth_source.uses_privileged  # sensor reads the true depth: the server says so
    finally:
        e1.close(), e2.close()


class _AlignedDepth:
    """A depth source that says it aligns to the true depth (as hf / moge do for relative models)."""

    name = "aligned"
    uses_privileged = True
    aligned_to_truth = "scale_shift"

    def __call__(self, obs, rng, privileged=None):
        from dataclasses import replace

        from rotenv.observation import PointMap

        return replace(PointMap.from_depth(privileged.depth_gt_m, obs.K), aligned_to_truth=self.aligned_to_truth)


def test_a_served_aligned_depth_source_is_recorded_as_aligned(served):
    """The alignment to the true depth reads privileged truth, so the records must say so, served or not."""
    srv = served("depth", component=_AlignedDepth(), name="aligned")
    env = make_env(depth="http", depth_kwargs={"url": srv.url}, num_objects=3)
    try:
        _, info = env.reset(seed=0)
        assert info["depth_aligned_to_truth"] == "scale_shift"
        _, _, *_, info = env.step(axis_action("roll", 6))
        assert info["depth_aligned_to_truth"] == "scale_shift"
        assert env._last_pair["cur"].point_map.aligned_to_truth == "scale_shift"  # it travelled with the map
        from rotenv.io.records import rows_from_info

        rows = rows_from_info(info, {"scene": "s", "episode": 0, "axis": "roll", "view": "6"})
        assert rows and all(r["depth_aligned_to_truth"] == "scale_shift" for r in rows)
    finally:
        env.close()


def test_depth_server_down_marks_every_object(served):
    env = make_env(depth="http", depth_kwargs={"url": f"http://127.0.0.1:{free_port()}", "retries": 0}, num_objects=4)
    try:
        _, info = env.reset(seed=1)
        errs = [e for e in info["errors"] if not e.startswith("not visible")]
        assert errs and all("depth source 'http' failed: TransportError:" in e for e in errs)
    finally:
        env.close()
