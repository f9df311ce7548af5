"""Study-style report on tiny sweeps: every table and plot, no NaN where data exists."""
import numpy as np
import pandas as pd
import pytest

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.reporting.report import write_study_report
from rotenv.io.records import load_records

SMALL = {"width": 320, "height": 240, "num_objects": 4}


@pytest.fixture(scope="module")
def pooled(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    frames = []
    for name, kw in (("gt", {"depth": "gt", "mde_metrics": True}),
                     ("sensor", {"depth": "sensor"}),
                     ("sensor_icp", {"depth": "sensor", "pose_stage": "icp"})):
        cfg = SweepConfig(step_deg=10.0, episodes=1, seed=0,
                          env_kwargs={"reconstructor": "prior_bias", "reconstructor_kwargs": {"alpha": 0.5},
                                      "gar": True, **SMALL, **kw})
        run_sweep(cfg, root / name, progress=False)
        frames.append(load_records(root / name))
    df = pd.concat(frames, ignore_index=True)
    return df, write_study_report(df, root / "report"), root


def test_every_table_and_figure_is_written(pooled):
    df, paths, root = pooled
    for k in ("table1_mde", "table2_layout", "table3_propagation", "pde_triple", "fig5_mde_canonical",
              "fig6_icp_c", "report"):
        assert paths[k].exists() and paths[k].stat().st_size > 0, k
    text = paths["report"].read_text()
    for heading in ("Table I", "Table II", "Table III", "PDE-style triple"):
        assert heading in text
    assert "**" in text  # best values in bold


def test_tables_have_no_nan_where_data_exists(pooled):
    df, paths, _ = pooled
    t2 = pd.read_csv(paths["table2_layout"])
    assert len(t2) == 6  # 3 pipelines x (without, with GAR)
    assert set(t2["stage"]) == {"one-stage", "two-stage"}
    assert t2[["rot_icp_c_deg", "trans_drift", "scale_drift", "pen_rate_delta"]].notna().all().all()
    t1 = pd.read_csv(paths["table1_mde"])
    assert set(t1["depth"]) == {"GTdep", "SENSORdep"}
    assert t1.drop(columns="depth").notna().all().all()
    # ground-truth depth: SC-nIoD is the sampling floor, well below the noisy sensor's; deltas ~0
    gt, sn = t1.set_index("depth").loc["GTdep"], t1.set_index("depth").loc["SENSORdep"]
    for a in "rpy":
        assert gt[f"sc_niod_{a}"] < sn[f"sc_niod_{a}"]
        assert abs(gt[f"abs_rel_delta_{a}"]) < 1e-9 and abs(gt[f"normal_err_delta_deg_{a}"]) < 1e-6
    t3 = pd.read_csv(paths["table3_propagation"])
    # prior_bias keeps the true scale, so its layout-side s-1 channel is constant: no correlation (NaN)
    assert t3.loc[t3["channel"] == "s_minus_1", "pearson_r"].isna().all()
    rest = t3[(t3["n"] >= 3) & (t3["channel"] != "s_minus_1")]
    assert len(rest) and rest[["pearson_r", "spearman_rho"]].notna().all().all()
    pde = pd.read_csv(paths["pde_triple"])
    assert len(pde) and pde[["mean_err_deg", "instability_deg", "inconsistency_deg"]].notna().all().all()


def test_prior_bias_layout_row_matches_its_records(pooled):
    df, paths, _ = pooled
    t2 = pd.read_csv(paths["table2_layout"]).set_index("pipeline")
    v = df[(df["depth"] == "gt") & df["valid"] & (df["angle_deg"] != 0)]
    assert t2.loc["GTdep-prior_bias[alpha=0.5]", "rot_err_deg"] == pytest.approx(v["rot_err_deg"].median())
    # every record is alpha |theta| (measured <= 5.2e-14 deg; alpha 0.485 is >= 0.15 deg off), so the median is
    # alpha times the median angle
    np.testing.assert_allclose(v["rot_err_deg"], 0.5 * v["angle_deg"].abs(), rtol=0, atol=1e-12)
    assert t2.loc["GTdep-prior_bias[alpha=0.5]", "rot_err_deg"] == pytest.approx(
        0.5 * v["angle_deg"].abs().median(), rel=0, abs=1e-12)


def test_pde_series_of_different_scenes_are_not_merged():
    """Episodes count from 0 in every scene and object names repeat: the PDE triple keys a series by scene
    and seed too. Two scenes with the same episode index and object name, computed by hand."""
    import pandas as pd

    from rotenv.reporting.tables import pde_table

    rows = []
    for scene, seed, errs in (("tabletop", 0, (1.0, 0.0, 1.0)), ("other", 7, (5.0, 4.0, 5.0))):
        for ang, e in zip((-10.0, 0.0, 10.0), errs):
            rows.append(dict(scene=scene, seed=seed, episode=0, object="box_0", axis="roll", angle_deg=ang,
                             valid=True, tilt_err_deg=e, depth="gt", reconstructor="geometric",
                             reconstructor_kwargs="{}", pose_stage=None))
    t = pde_table(pd.DataFrame(rows))
    assert len(t) == 1 and t["series"].iloc[0] == 2
    assert t["mean_err_deg"].iloc[0] == pytest.approx((2 / 3 + 14 / 3) / 2)
    assert t["instability_deg"].iloc[0] == pytest.approx(np.std([1.0, 0.0, 1.0]))
    assert t["inconsistency_deg"].iloc[0] == pytest.approx(1.0)  # merged series: 3.0
