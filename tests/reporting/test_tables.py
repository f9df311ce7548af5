"""rotenv.reporting.tables: the PDE table keeps the series of different scenes apart."""
import numpy as np
import pandas as pd
import pytest


def test_pde_series_of_different_scenes_are_not_merged():
    """Episodes count from 0 in every scene and object names repeat: the PDE triple keys a series by scene
    and seed too. Two scenes with the same episode index and object name, computed by hand."""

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
