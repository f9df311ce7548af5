"""rotenv.recon.http: a reconstructor served over real HTTP on 127.0.0.1 gives the in-process records, a
resumed sweep re-runs the views that failed in transit, and the privileged view is sent only to a server
that declares it."""
from __future__ import annotations

import json

import pytest

from helpers import SMALL, axis_action, free_port, make_env, same_info
from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.errors import NothingMeasuredError
from rotenv.remote.server import serve_in_thread

#: slow: sweeps through an HTTP server
pytestmark = pytest.mark.slow


IDENTITY_COLS = ("reconstructor", "reconstructor_kwargs", "depth", "served", "step_ms")


def _sweep_cfg(**env) -> SweepConfig:
    return SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,), env_kwargs={**SMALL, "num_objects": 4, **env})


def _metrics(df):
    return df.drop(columns=[c for c in IDENTITY_COLS if c in df]).reset_index(drop=True)


def test_served_oracle_sweep_equals_in_process(served, tmp_path):
    import pandas as pd

    srv = served()
    ref = run_sweep(_sweep_cfg(reconstructor="oracle"), tmp_path / "local", progress=False)
    rem = run_sweep(_sweep_cfg(reconstructor="http", reconstructor_kwargs={"url": srv.url}), tmp_path / "http",
                    progress=False)
    a, b = pd.read_parquet(ref["records_parquet"]), pd.read_parquet(rem["records_parquet"])
    assert len(a) == 5 * 4 and a["valid"].sum() >= 10  # 5 views x 4 objects, most of them valid
    pd.testing.assert_frame_equal(_metrics(a), _metrics(b), check_exact=True)
    assert (b["reconstructor"] == "http").all()
    assert srv.n_requests == 5 + 1  # one request per view (reference + 5 steps; the 0 deg view is a step)


def test_resume_retries_views_that_failed_in_transit(served, tmp_path):
    import pandas as pd

    port = free_port()
    cfg = _sweep_cfg(reconstructor="http",
                     reconstructor_kwargs={"url": f"http://127.0.0.1:{port}", "retries": 0})
    out = tmp_path / "sweep"
    with pytest.raises(NothingMeasuredError, match="transport") as e:  # loud, with its records written
        run_sweep(cfg, out, progress=False)
    first = pd.read_parquet(e.value.paths["records_parquet"])
    assert not first["valid"].any() and first["error"].str.contains("TransportError:").any()  # nothing lost
    journal = [json.loads(x) for x in (out / "records.journal").read_text().splitlines()]
    assert len(journal) == 5 and all(e.get("retry") for e in journal)
    srv = served(port=port)  # the server is back
    second = pd.read_parquet(run_sweep(cfg, out, progress=False)["records_parquet"])
    ref = pd.read_parquet(run_sweep(_sweep_cfg(reconstructor="oracle"), tmp_path / "local",
                                    progress=False)["records_parquet"])
    pd.testing.assert_frame_equal(_metrics(second), _metrics(ref), check_exact=True)
    assert srv.n_requests == 6
    third = run_sweep(cfg, out, progress=False)  # all done now: nothing runs again
    assert srv.n_requests == 6 and len(pd.read_parquet(third["records_parquet"])) == len(ref)


def test_privileged_view_is_sent_only_to_a_server_that_declares_it():
    """A served geometric baseline (no truth) gets the observation only and gives the in-process records;
    a served oracle gets the truth as well."""
    from rotenv.registry import RECONSTRUCTORS
    from rotenv.remote.server import RotenvServer

    class Recording(RotenvServer):
        def reconstruct(self, req):
            self.seen = set(req.arrays) | {f"{m}.ply" for m in req.meshes} | set(req.meta)
            return super().reconstruct(req)

    for name, privileged in (("geometric", False), ("oracle", True)):
        srv = Recording(RECONSTRUCTORS.make(name), "reconstructor", name)
        serve_in_thread(srv)
        e1 = make_env(reconstructor=name, num_objects=4)
        e2 = make_env(reconstructor="http", reconstructor_kwargs={"url": srv.url}, num_objects=4)
        try:
            _, i1 = e1.reset(seed=8)
            _, i2 = e2.reset(seed=8)
            same_info(i1, i2)
            *_, i1 = e1.step(axis_action("yaw", -12))
            *_, i2 = e2.step(axis_action("yaw", -12))
            same_info(i1, i2)
        finally:
            e1.close(), e2.close()
            srv.shutdown(), srv.server_close()
        assert {"rgb", "instance", "K", "points_cam", "valid", "K_used", "indices"} <= srv.seen
        truth = {"privileged", "truth", "R_cur_ref", "t_cur_ref", "depth_gt_m", "truth0_R", "truth0.ply"}
        assert (truth <= srv.seen) if privileged else not (truth & srv.seen), (name, srv.seen)
