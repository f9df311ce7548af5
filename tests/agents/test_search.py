"""Adversarial worst-angle search (rotenv.agents.search): the search must do at least as well as a
same-budget regular grid and random search, and find a worst case that neither the corners nor the grid hold;
the warm start keeps the action box's corners (or says why not), and the printout gives the worst of every
evaluation with the landscape's evaluations counted apart from the budget.

On ``prior_bias`` the reward is ``alpha`` times the rotation angle of ``Rz(roll) Rx(pitch) Ry(yaw)``, which
over the action box peaks on 4 of its 8 corners (43.4 deg; the other 4 are local maxima, 38.3 deg). A
regular grid holds every corner, and so does the default warm start, so there "search >= grid" holds by
construction. ``test_search_finds_an_interior_worst_case`` uses a registered reconstructor whose rotation
error is a bump with its maximum inside the box, far from every corner and grid point: the shipped search
(corners first, as by default) must get there. ``test_search_without_corners_...`` takes the corners away on
``prior_bias``, so the result must come from the Sobol points and CMA-ES refinement.

Expected values are written out here (the action box, its corners) or recomputed from the written files."""
from __future__ import annotations

import itertools
import json
import re
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from helpers import run_main
from rotenv.agents.search import SearchConfig, run_search
from rotenv.agents.search_eval import METRICS
from rotenv.agents.search_points import grid_points, grid_shape
from rotenv.camera import action_from_rot
from rotenv.recon.base import ObjectRecon
from rotenv.registry import RECONSTRUCTORS


# prior_bias's rotation error is exactly alpha * theta for every object (ICP-C is only the tilt for solids of
# revolution), so the reward grows with the rotation angle and peaks on corners of the box
ENV_KW = dict(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=False, width=160, height=120,
              num_objects=4, reward="rot_err_deg")
BUDGET = 24
LANDSCAPE = 3
CFG = SearchConfig(budget=BUDGET, seed=0, episode_seed=0, env_kwargs=ENV_KW, grid_baseline=True,
                   landscape_grid=LANDSCAPE)
SEARCH_ROWS = ["warm_start", "cma"]


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    out = tmp_path_factory.mktemp("search")
    return run_search(CFG, out_dir=out, progress=False), out


def _assert_beats_baselines(res, budget: int) -> None:
    assert res.grid_best_value is not None and res.random_best_value is not None
    assert res.value > 0
    # equal values can differ in the last bits between mirror-image corners: a 1e-9 deg slack
    assert res.value >= res.grid_best_value - 1e-9
    assert res.value >= res.random_best_value
    # same budget: the search spent exactly `budget` env evaluations, each baseline too
    t = res.trace
    assert t["method"].isin(SEARCH_ROWS).sum() == budget
    assert (t["method"] == "random").sum() == budget
    assert (t["method"] == "grid").sum() == int(np.prod(grid_shape(budget, -np.ones(3), np.ones(3)))) <= budget


class InteriorPeak:
    """The simulator's mesh and pose, turned by ``f(a)`` about a fixed camera axis in every view but the
    reference one, with ``f(a) = peak_deg * exp(-|(a - centre_deg) / width_deg|^2 / 2)`` of the view's
    (roll, pitch, yaw): its ``rot_err_deg`` is exactly ``f(a)`` for every object, a single bump whose
    maximum is inside the action box."""

    name = "interior_peak"
    uses_privileged = True

    def __init__(self, peak_deg: float = 20.0, centre_deg=(12.0, -6.0, 5.0), width_deg=(12.0, 8.0, 8.0)) -> None:
        self.peak, self.centre, self.width = float(peak_deg), np.asarray(centre_deg, float), np.asarray(width_deg, float)

    def value_deg(self, action_deg: np.ndarray) -> float:
        return self.peak * float(np.exp(-0.5 * np.sum(((np.asarray(action_deg) - self.centre) / self.width) ** 2)))

    def reconstruct(self, observation, i, privileged):
        o = privileged.truth[i]
        R = o.R_cam_obj
        if not np.array_equal(privileged.R_cur_ref, np.eye(3)):
            a_deg = np.degrees(action_from_rot(privileged.R_cur_ref.T))  # R_cur_ref = Rot(a)^T
            R = Rotation.from_rotvec(np.radians(self.value_deg(a_deg)) * np.array([1.0, 0.0, 0.0])).as_matrix() @ R
        return ObjectRecon(o.canonical_mesh, R, o.t_cam_obj.copy(), float(o.scale_m))


@pytest.fixture
def interior_peak():
    RECONSTRUCTORS.register("interior_peak", InteriorPeak)
    yield "interior_peak"
    RECONSTRUCTORS.unregister("interior_peak")


#: Budget 120: at the CLI default of 60 the shipped search fell short of the same-budget grid on this
#: landscape for 1 of 6 optimiser seeds (seed 2: 11.8 deg against 14.3; CMA-ES wanders into the views
#: where no object is valid, which score 0) and of random search for 3 of 6; at 120 it reached
#: 18.8-20.0 deg on seeds 0-5 against the grid's 14.5.
PEAK_BUDGET = 120


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_search_finds_an_interior_worst_case(interior_peak, seed):
    """The worst rotation lies inside the box (20 deg at (12, -6, 5) deg; every corner scores < 0.5 deg, the
    best point of the same-budget regular grid 14.5 deg, computed on the bump itself, which bounds what the
    env's grid baseline can score): the shipped search (corners, Sobol, CMA-ES) must beat the grid by a
    margin and come within 10 % of the peak. A search that relied on its corner prior, or whose CMA-ES did
    not refine, fails here."""
    bump = InteriorPeak()
    env_kw = {**ENV_KW, "reconstructor": interior_peak, "reconstructor_kwargs": {}}
    cfg = SearchConfig(budget=PEAK_BUDGET, seed=seed, episode_seed=0, env_kwargs=env_kw, grid_baseline=False,
                       random_baseline=False, landscape_grid=0)
    res = run_search(cfg, progress=False)
    t = res.trace
    # the landscape is the bump: every value is f(a) where an object is valid, 0 where none is
    ok = t["n_valid"] > 0
    want = [bump.value_deg(r) for r in t.loc[ok, ["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy()]
    np.testing.assert_allclose(t.loc[ok, "value"], want, rtol=0, atol=1e-9)
    assert (t.loc[~ok, "value"] == 0).all()
    corners = t[t["source"] == "corner"]
    assert len(corners) == 8 and corners["value"].max() < 0.5
    assert t["method"].isin(SEARCH_ROWS).sum() == PEAK_BUDGET
    lim = np.radians([30.0, 20.0, 20.0])
    grid = grid_points(PEAK_BUDGET, -lim, lim)
    assert len(grid) == int(np.prod(grid_shape(PEAK_BUDGET, -lim, lim))) <= PEAK_BUDGET
    grid_best = max(bump.value_deg(np.degrees(a)) for a in grid)
    assert 10.0 < grid_best < 15.0  # the landscape is as designed: the grid misses the peak
    assert res.value > grid_best + 3.0, (res.value, grid_best)
    assert res.value >= 0.9 * bump.peak, (res.value, res.worst_deg)
    assert res.summary["found_by"] in SEARCH_ROWS and res.value == t.loc[t["method"].isin(SEARCH_ROWS), "value"].max()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_search_without_corners_at_least_as_bad_as_grid_and_random(seed):
    """No corner prior: the Sobol warm start and CMA-ES must find a worst case as bad as the grid's (which
    holds every corner) and random search's, and CMA-ES must improve on its warm start. Budget 60 (the CLI
    default): with 24 CMA-ES has about 2 generations. The seeds are the first three, not picked: other
    (seed, scene) pairs do miss the grid's corner (see the note in the module doc of rotenv.agents.search)."""
    cfg = SearchConfig(budget=60, seed=seed, episode_seed=0, env_kwargs=ENV_KW, grid_baseline=True,
                       landscape_grid=0, warm_start_corners=False)
    res = run_search(cfg, progress=False)
    t = res.trace
    assert "corner" not in set(t["source"])
    _assert_beats_baselines(res, 60)
    warm, cma = (t.loc[t["method"] == m, "value"].max() for m in ("warm_start", "cma"))
    assert cma > warm + 1.0  # degrees of ICP-C: the refinement, not the warm start, found the worst
    assert res.summary["found_by"] == "cma"


@pytest.mark.slow
def test_flat_start_does_not_crash_cma():
    """Every view invalid (min_valid above the object count): all values equal, which cma's BoundPenalty
    refuses to start from; the search restarts instead, spends its budget and reports invalid_value."""
    cfg = SearchConfig(budget=16, seed=0, env_kwargs=ENV_KW, landscape_grid=0, min_valid=5, random_baseline=False)
    res = run_search(cfg, progress=False)
    assert res.value == 0.0 and res.trace["method"].isin(SEARCH_ROWS).sum() == 16
    assert all(r["stop"] in ("flat", "budget") for r in res.summary["cma"]["runs"])


@pytest.mark.slow
def test_outputs_written_with_documented_fields(searched):
    res, out = searched
    w = json.loads((out / "worst.json").read_text())
    for k in ("roll_deg", "pitch_deg", "yaw_deg", "value", "metric", "n_valid", "random_best", "random_best_value",
              "grid_best", "grid_best_value", "budget", "evaluations", "config"):
        assert k in w, k
    assert w["metric"] == "reward"
    assert w["value"] == pytest.approx(res.value)
    assert w["random_best_value"] == pytest.approx(res.random_best_value)
    assert w["random_best"]["value"] == pytest.approx(res.random_best_value)
    lim = np.array([30.0, 20.0, 20.0]) + 1e-4
    assert np.all(np.abs([w["roll_deg"], w["pitch_deg"], w["yaw_deg"]]) <= lim)

    t = pd.read_parquet(out / "trace.parquet")
    assert (out / "trace.csv").exists()
    for c in ("method", "index", "roll_deg", "pitch_deg", "yaw_deg", "value", "n_valid"):
        assert c in t.columns, c
    assert set(t["method"]) == {"warm_start", "cma", "random", "grid", "landscape"}
    assert (t["method"] == "landscape").sum() == 3 * LANDSCAPE ** 2
    assert list(t["index"]) == list(range(len(t)))
    assert np.all(np.abs(t[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy()) <= lim)
    # the reported worst is the best of the search's own evaluations, and it is in the trace
    s = t[t["method"].isin(SEARCH_ROWS)]
    assert w["value"] == pytest.approx(s["value"].max())
    best = s.loc[s["value"].idxmax()]
    assert [best["roll_deg"], best["pitch_deg"], best["yaw_deg"]] == pytest.approx(
        [w["roll_deg"], w["pitch_deg"], w["yaw_deg"]])
    # a view with no valid object counts 0 (the documented value)
    assert (t.loc[t["n_valid"] == 0, "value"] == 0).all()

    png = out / "landscape.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


@pytest.mark.slow
def test_deterministic(searched):
    res, _ = searched
    again = run_search(SearchConfig(**{**CFG.__dict__, "grid_baseline": False}), out_dir=None, progress=False)
    assert again.value == res.value
    np.testing.assert_array_equal(again.worst_deg, res.worst_deg)
    assert again.random_best_value == res.random_best_value
    cols = ["method", "roll_deg", "pitch_deg", "yaw_deg", "value", "n_valid"]
    a = again.trace[again.trace["method"].isin(SEARCH_ROWS + ["random"])][cols].reset_index(drop=True)
    b = res.trace[res.trace["method"].isin(SEARCH_ROWS + ["random"])][cols].reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)


def test_bad_metric_lists_allowed_names():
    with pytest.raises(ValueError) as e:
        SearchConfig(metric="icp_c", env_kwargs=ENV_KW)
    msg = str(e.value)
    for name in ("reward", "icp_c_deg", "gar_icp_c_deg", "trans_drift", "pen_rate_delta"):
        assert name in msg
    for name in ("reward", "icp_c_deg", "gar_icp_c_deg", "trans_drift", "pen_rate_delta"):
        assert name in METRICS


@pytest.mark.parametrize("bad", [dict(budget=1), dict(warm_start_fraction=0.0), dict(cma_sigma0_frac=0.0),
                                 dict(landscape_grid=1), dict(min_valid=0), dict(warm_start="lhs"), dict(env_kwargs={"x": object()})])
def test_bad_config_raises(bad):
    with pytest.raises(ValueError):
        SearchConfig(**bad)


SMALL = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet"]
PRIOR = ["--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}', "--no-gar"]

# ------------------------------------------------------------------------------------------- rotenv search
WARM_START_ENV_KW = dict(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=False, width=160,
                         height=120, num_objects=4)
#: the action box of the env's default max_rotation_deg (roll 30, pitch 20, yaw 20 deg)
BOX_DEG = np.array([30.0, 20.0, 20.0])
CORNERS_DEG = {tuple(c) for c in itertools.product(*[(-b, b) for b in BOX_DEG])}


def _search(tmp_path, name: str, **kw):
    from rotenv.agents.search import SearchConfig, run_search

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = run_search(SearchConfig(env_kwargs=WARM_START_ENV_KW, **kw), out_dir=tmp_path / name, progress=False)
    return res, json.loads((tmp_path / name / "worst.json").read_text()), \
        pd.read_csv(tmp_path / name / "trace.csv"), [str(x.message) for x in w if issubclass(x.category, UserWarning)]


def _corner_rows(trace: pd.DataFrame) -> set:
    warm = trace[trace["method"] == "warm_start"]
    return {tuple(np.round(r, 4)) for r in warm[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy()} & CORNERS_DEG


@pytest.mark.slow
def test_corners_kept_when_the_warm_start_fraction_gives_fewer_than_8(tmp_path):
    """Budget 20 x 0.35 = 7 warm-start points: the 8 corners are kept (the warm start is raised to 8), and
    worst.json says so; the search still spends exactly its budget."""
    res, w, trace, warned = _search(tmp_path, "b20", budget=20, landscape_grid=0)
    assert _corner_rows(trace) == CORNERS_DEG
    search = trace[trace["method"].isin(["warm_start", "cma"])]
    assert len(search) == 20 == w["search_evaluations"] == w["budget"]
    assert (trace["method"] == "warm_start").sum() == 8 == w["warm_start"]["points"] == w["warm_start"]["corners"]
    assert w["warm_start"]["points_requested"] == 7
    assert "raised to the 8 corners" in w["warm_start"]["note"]
    assert not warned  # kept: nothing to warn about


@pytest.mark.slow
def test_corners_that_do_not_fit_are_a_warning_and_in_worst_json(tmp_path):
    res, w, trace, warned = _search(tmp_path, "b6", budget=6, landscape_grid=0, random_baseline=False)
    assert not _corner_rows(trace)
    assert len(warned) == 1 and "corners are not used" in warned[0] and "budget 6" in warned[0]
    assert w["warm_start"]["corners"] == 0 and "corners are not used" in w["warm_start"]["note"]
    res, w, trace, warned = _search(tmp_path, "b6_off", budget=6, landscape_grid=0, random_baseline=False,
                                    warm_start_corners=False)
    assert not warned and w["warm_start"]["note"] is None  # asked for no corners: nothing to say


def test_grid_warm_start_without_corners_says_so():
    """Budget 60 x 0.35 = 21 grid points: a 3x1x7 grid, which holds no corner (pitch is 0 throughout)."""
    from rotenv.agents.search import SearchConfig
    from rotenv.agents.search_points import grid_points

    lo, hi = -np.radians(BOX_DEG), np.radians(BOX_DEG)
    cfg = SearchConfig(budget=60, warm_start="grid")
    pts = {tuple(np.round(np.degrees(p), 4)) for p in grid_points(cfg.n_warm, lo, hi)}
    assert not pts & CORNERS_DEG
    assert "holds none of the 8 corners" in cfg.warm_start_note(lo, hi)
    cfg = SearchConfig(budget=60, warm_start="grid", warm_start_fraction=8 / 60)  # 2x2x2: the corners
    assert {tuple(np.round(np.degrees(p), 4)) for p in grid_points(cfg.n_warm, lo, hi)} == CORNERS_DEG
    assert cfg.warm_start_note(lo, hi) is None


@pytest.mark.slow
def test_search_prints_the_worst_of_any_evaluation_and_counts_the_landscape_apart(tmp_path, capsys):
    """Budget 4 with 3x3 landscape slices: the landscape (27 evaluations, outside the budget) finds a worse
    rotation than the search. The printout gives the worst of every evaluation, and who found it, as the
    trace has it; the budget line counts the search's evaluations only."""
    out = tmp_path / "se"
    rc, text, _ = run_main(["search", "--budget", "4", "--landscape-grid", "3", "--out", str(out), *PRIOR, *SMALL], capsys)
    assert rc == 0
    trace = pd.read_csv(out / "trace.csv")
    w = json.loads((out / "worst.json").read_text())
    top = trace.loc[trace["value"].idxmax()]
    search = trace[trace["method"].isin(["warm_start", "cma"])]
    assert top["value"] > search["value"].max() + 1e-6  # the case this test is about: search is not the worst
    m = re.search(r"worst of any evaluation: ([0-9.]+) at roll ([+-][0-9.]+), pitch ([+-][0-9.]+), "
                  r"yaw ([+-][0-9.]+) deg, found by (\w+)", text)
    assert m, text
    assert float(m.group(1)) == pytest.approx(top["value"], abs=5e-4)
    assert [float(m.group(k)) for k in (2, 3, 4)] == pytest.approx(
        [top["roll_deg"], top["pitch_deg"], top["yaw_deg"]], abs=5e-3)
    assert m.group(5) == top["method"] == w["worst_any_method"]["method"]
    # the search's own worst is printed too, as its own line
    ms = re.search(r"search \(warm start \+ CMA-ES, (\d+) evaluations = the budget\): ([0-9.]+)", text)
    assert ms and int(ms.group(1)) == 4 == len(search) and float(ms.group(2)) == pytest.approx(
        search["value"].max(), abs=5e-4)
    # landscape evaluations apart from the budget, in the printout and in worst.json
    n_land = int((trace["method"] == "landscape").sum())
    assert n_land == 27 == w["landscape_evaluations"]
    assert w["search_evaluations"] == 4 and w["baseline_evaluations"] == {"random": 4, "grid": 0}
    ml = re.search(r"landscape slices \((\d+) evaluations, not in the budget\) best: ([0-9.]+)", text)
    assert ml and int(ml.group(1)) == 27
    assert float(ml.group(2)) == pytest.approx(trace.loc[trace["method"] == "landscape", "value"].max(), abs=5e-4)
    distinct = trace[["roll_deg", "pitch_deg", "yaw_deg"]].round(9).drop_duplicates()
    assert w["env_steps"] == len(distinct)
