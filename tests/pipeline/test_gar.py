"""Tests of Gravity-Aware Refinement (rotenv.pipeline.gar) against a naive dense autograd reference and
invariants, and in the env: GAR lowers prior_bias's tilt and does not hurt on average."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv import so3
from rotenv.metrics.pointcloud import sample_surface
from rotenv.pipeline.gar import GARConfig, GARResult, gar_loss, refine_rotation


def _canonical_mesh(extents=(1.0, 0.6, 0.3), bump_at=(0.3, 0.15, 0.2), bump=(0.3, 0.2, 0.2)) -> trimesh.Trimesh:
    """An asymmetric box with an off-centre bump, in the canonical frame (bbox-centred, max extent 1)."""
    body = trimesh.creation.box(extents=extents)
    knob = trimesh.creation.box(extents=bump)
    knob.apply_translation(bump_at)
    mesh = trimesh.util.concatenate([body, knob])
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    mesh.apply_scale(1.0 / mesh.extents.max())
    return mesh


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    """Geodesic angle (deg) between rotations A and B (atan2 form: accurate near 0 and 180 deg)."""
    return float(so3.relative_angle_deg(A, B))


def _perturb(R: np.ndarray, deg: float, rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(np.radians(deg) * axis).as_matrix() @ R


def _tilt_deg(R: np.ndarray, g: np.ndarray) -> float:
    """Angle (deg) between the upright axis R e_z and the line of gravity (either sign)."""
    u = R[:, 2]
    return float(so3.vector_angle_deg(u if u @ g >= 0.0 else -u, g))


@pytest.fixture
def torch():
    """torch, for the tests against the naive autograd reference, the only ones that need it: they alone
    are skipped where it is not installed."""
    return pytest.importorskip("torch", reason="the naive autograd reference needs torch (pip install torch)")


def _naive_refine(torch, R, t, s, C, Y, g, lam, steps=300) -> float:
    """Naive reference: dense torch.cdist Chamfer + gravity term, axis-angle parameter, Adam.

    Returns the best exact loss seen over the run (float64 throughout).
    """
    dt = torch.float64
    R0 = torch.tensor(R, dtype=dt)
    Ct, Yt, tt, gt = (torch.tensor(a, dtype=dt) for a in (C, Y, t, g))
    diag = torch.linalg.norm(Yt.max(0).values - Yt.min(0).values)
    w = torch.zeros(3, dtype=dt, requires_grad=True)
    opt = torch.optim.Adam([w], lr=0.02)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=2e-4)
    zero = torch.zeros((), dtype=dt)

    def loss_fn(w):
        K = torch.stack([
            torch.stack([zero, -w[2], w[1]]),
            torch.stack([w[2], zero, -w[0]]),
            torch.stack([-w[1], w[0], zero]),
        ])
        Rw = torch.linalg.matrix_exp(K) @ R0
        X = s * Ct @ Rw.T + tt
        D = torch.cdist(X, Yt)
        cd = 0.5 * (D.min(dim=1).values.mean() + D.min(dim=0).values.mean())
        return cd / diag + lam * (1.0 - (Rw[:, 2] @ gt) ** 2)

    best = float("inf")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 400 x 400 problems run faster on one thread than on two
    try:
        for _ in range(steps):
            opt.zero_grad()
            loss = loss_fn(w)
            best = min(best, float(loss.detach()))
            loss.backward()
            opt.step()
            sched.step()
        with torch.no_grad():
            best = min(best, float(loss_fn(w)))
    finally:
        torch.set_num_threads(threads)
    return best


def _scene(rng: np.random.Generator, mesh: trimesh.Trimesh, n: int, seed: int, same_points: bool = False):
    """Canonical points C (n, 3), a true layout (R, t, s), and Y = exact surface samples of s R C + t."""
    C = sample_surface(mesh, n, seed=seed)
    C_obs = C if same_points else sample_surface(mesh, n, seed=seed + 1000)
    R_true = Rotation.random(random_state=seed).as_matrix()
    t = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.0)])
    s = float(rng.uniform(0.1, 0.3))
    Y = s * C_obs @ R_true.T + t
    return C, Y, R_true, t, s


def test_gar_loss_is_chamfer_plus_gravity_term():
    """Y = s R C + t exactly (same points): CD is 0, so the loss is lambda (1 - (u.g)^2) alone."""
    rng = np.random.default_rng(0)
    C, Y, R, t, s = _scene(rng, _canonical_mesh(), 300, seed=1, same_points=True)
    g = np.array([0.0, 1.0, 0.0])
    assert gar_loss(R, t, s, C, Y, g, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert gar_loss(R, t, s, C, Y, g, 2.0) == pytest.approx(2.0 * (1.0 - (R[:, 2] @ g) ** 2), abs=1e-12)
    # upright along -g costs nothing either: the term asks for parallel axes only
    R_up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # R e_z = -y
    assert R_up[:, 2] @ g == pytest.approx(-1.0)
    assert gar_loss(R_up, t, s, C, s * C @ R_up.T + t, g, 5.0) == pytest.approx(0.0, abs=1e-12)


def test_gar_loss_rotation_convention_is_column_vectors():
    """X = s R C + t (docs/conventions.md), not the paper's row-vector s C R + t."""
    rng = np.random.default_rng(1)
    C, Y, R, t, s = _scene(rng, _canonical_mesh(), 300, seed=2, same_points=True)
    g = np.array([0.0, 0.0, 1.0])
    assert gar_loss(R, t, s, C, Y, g, 0.0) < 1e-12
    assert gar_loss(R.T, t, s, C, Y, g, 0.0) > 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("case", range(4))
def test_not_worse_than_naive_autograd_reference(case: int, torch):
    """On asymmetric shapes and perturbed starts the fast solver's exact loss <= naive Adam's + tol."""
    rng = np.random.default_rng(100 + case)
    mesh = _canonical_mesh(
        extents=(1.0, rng.uniform(0.4, 0.8), rng.uniform(0.2, 0.5)),
        bump_at=(rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), 0.2),
    )
    C, Y, R_true, t, s = _scene(rng, mesh, 400, seed=10 + case)
    Y = Y + rng.normal(scale=0.002 * s, size=Y.shape)  # mild sensor noise
    g = Rotation.random(random_state=50 + case).as_matrix()[:, 0]
    lam = (0.0, 0.5, 2.0, 0.5)[case]
    R0 = _perturb(R_true, rng.uniform(8.0, 14.0), rng)

    # default solver settings; 400 points <= n_points, so the solver's objective is the exact one up to its
    # soft minimum (soft_neighbours=1 would be the exact one: checked in test_gar_stability.py)
    res = refine_rotation(R0, t, s, C, Y, g, GARConfig(lambda_grav=lam))
    fast = gar_loss(res.R, t, s, C, Y, g, lam)
    naive = _naive_refine(torch, R0, t, s, C, Y, g, lam)
    start = gar_loss(R0, t, s, C, Y, g, lam)
    assert res.loss_final <= res.loss_init
    assert fast < start
    assert fast <= naive * (1.0 + 1e-3) + 1e-6, (fast, naive, start)


@pytest.mark.parametrize("same_points", [True, False])
def test_recovers_true_rotation_without_gravity(same_points: bool):
    """lambda = 0, Y exact samples of s R_true C + t, starts 10-15 deg off: back within 1 deg."""
    rng = np.random.default_rng(7)
    mesh = _canonical_mesh()
    g = np.array([0.0, 1.0, 0.0])
    for k in range(4):
        C, Y, R_true, t, s = _scene(rng, mesh, 2000, seed=20 + k, same_points=same_points)
        R0 = _perturb(R_true, rng.uniform(10.0, 15.0), rng)
        res = refine_rotation(R0, t, s, C, Y, g, GARConfig(lambda_grav=0.0))
        assert _angle_deg(res.R, R_true) < 1.0, (k, _angle_deg(R0, R_true), _angle_deg(res.R, R_true))


def test_large_lambda_makes_upright_parallel_to_gravity():
    """Data consistent with a 15 deg tilt, large lambda: the refined upright is within 1 deg of +-g."""
    rng = np.random.default_rng(3)
    mesh = _canonical_mesh()
    for k, sign in enumerate((1.0, -1.0, 1.0)):
        g = Rotation.random(random_state=60 + k).as_matrix()[:, 1]
        # an upright pose (u = sign * g) with a random yaw about g, then tilted by 15 deg
        R_up = Rotation.align_vectors([sign * g], [[0.0, 0.0, 1.0]])[0].as_matrix()
        R_up = Rotation.from_rotvec(g * rng.uniform(-np.pi, np.pi)).as_matrix() @ R_up
        assert _tilt_deg(R_up, g) < 1e-9  # measured <= 3e-12 (arccos of the dot product: up to 2.6e-6)
        tilt_axis = np.cross(g, rng.normal(size=3))
        tilt_axis /= np.linalg.norm(tilt_axis)
        R0 = Rotation.from_rotvec(np.radians(15.0) * tilt_axis).as_matrix() @ R_up
        C = sample_surface(mesh, 1500, seed=30 + k)
        t, s = np.array([0.0, 0.1, 0.8]), 0.2
        Y = s * sample_surface(mesh, 1500, seed=40 + k) @ R0.T + t  # the point map agrees with the tilt
        assert _tilt_deg(R0, g) == pytest.approx(15.0, abs=1e-9)
        res = refine_rotation(R0, t, s, C, Y, g, GARConfig(lambda_grav=100.0))
        assert _tilt_deg(res.R, g) < 1.0
        assert res.loss_final < res.loss_init


def test_loss_never_increases_on_random_inputs():
    rng = np.random.default_rng(11)
    for k in range(25):
        n, m = int(rng.integers(5, 1500)), int(rng.integers(5, 1500))
        C = rng.uniform(-0.5, 0.5, size=(n, 3)) * rng.uniform(0.1, 1.0, size=3)
        R_true = Rotation.random(random_state=k).as_matrix()
        t = rng.normal(size=3)
        s = float(rng.uniform(0.01, 2.0))
        if k % 2:  # unrelated observation
            Y = rng.normal(size=(m, 3)) * rng.uniform(0.01, 1.0) + t
        else:  # related, noisy, partial
            Y = (s * C @ R_true.T + t)[: max(2, n // 2)] + rng.normal(scale=0.01 * s, size=(max(2, n // 2), 3))
        g = rng.normal(size=3)
        g /= np.linalg.norm(g)
        R0 = Rotation.random(random_state=1000 + k).as_matrix()
        cfg = GARConfig(lambda_grav=float(rng.choice([0.0, 0.5, 10.0])), n_points=int(rng.choice([64, 512])))
        res = refine_rotation(R0, t, s, C, Y, g, cfg)
        assert isinstance(res, GARResult)
        assert res.loss_final <= res.loss_init
        assert 0 <= res.iterations <= cfg.max_iters
        assert res.R.shape == (3, 3)
        np.testing.assert_allclose(res.R.T @ res.R, np.eye(3), atol=1e-9)
        assert np.linalg.det(res.R) == pytest.approx(1.0, abs=1e-9)


def test_deterministic_and_max_iters_zero_returns_start():
    rng = np.random.default_rng(5)
    C, Y, R_true, t, s = _scene(rng, _canonical_mesh(), 3000, seed=3)
    g = np.array([0.0, 1.0, 0.0])
    R0 = _perturb(R_true, 12.0, rng)
    a = refine_rotation(R0, t, s, C, Y, g)
    b = refine_rotation(R0, t, s, C, Y, g)
    np.testing.assert_array_equal(a.R, b.R)
    assert a.loss_final == b.loss_final
    z = refine_rotation(R0, t, s, C, Y, g, GARConfig(max_iters=0))
    np.testing.assert_array_equal(z.R, R0)
    assert z.iterations == 0 and z.loss_final == z.loss_init == a.loss_init


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lambda_grav": -0.1},
        {"lambda_grav": float("nan")},
        {"lambda_grav": "1"},
        {"n_points": 0},
        {"n_points": 10.5},
        {"n_points": True},
        {"n_tree_points": 0},
        {"max_iters": -1},
        {"ftol": -1e-3},
        {"xtol_rad": float("inf")},
        {"irls_eps": 0.0},
        {"seed": -1},
    ],
)
def test_invalid_config_raises(kwargs):
    (name,) = kwargs
    with pytest.raises(ValueError, match=name):
        GARConfig(**kwargs)


def test_config_is_frozen():
    cfg = GARConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lambda_grav = 2.0  # type: ignore[misc]


def _good_inputs():
    rng = np.random.default_rng(0)
    C = rng.uniform(-0.5, 0.5, size=(50, 3))
    return dict(R=np.eye(3), t=np.zeros(3), s=0.2, C=C, Y=0.2 * C + 0.01, g=np.array([0.0, 1.0, 0.0]))


@pytest.mark.parametrize(
    "name, value, shape_text",
    [
        ("R", np.eye(3)[:, :2], "(3, 2)"),
        ("R", np.eye(4), "(4, 4)"),
        ("t", np.zeros(2), "(2,)"),
        ("t", np.zeros((1, 3)), "(1, 3)"),
        ("C", np.zeros((10, 2)), "(10, 2)"),
        ("C", np.zeros((0, 3)), "(0, 3)"),
        ("Y", np.zeros((7, 4)), "(7, 4)"),
        ("Y", np.zeros(3), "(3,)"),
        ("g", np.array([[0.0, 1.0, 0.0]]), "(1, 3)"),
        ("s", np.array([0.2, 0.2]), "(2,)"),
    ],
)
@pytest.mark.parametrize("fn", ["refine", "loss"])
def test_shape_errors_name_the_shape(name, value, shape_text, fn):
    kw = _good_inputs()
    kw[name] = value
    with pytest.raises(ValueError) as err:
        if fn == "refine":
            refine_rotation(**kw)
        else:
            gar_loss(**kw, lambda_grav=0.5)
    assert name in str(err.value) and shape_text in str(err.value)


@pytest.mark.parametrize(
    "name, value, text",
    [
        ("R", np.diag([1.0, 1.0, -1.0]), "rotation"),
        ("R", 2.0 * np.eye(3), "rotation"),
        ("g", np.array([0.0, 9.81, 0.0]), "unit"),
        ("s", -0.2, "positive"),
        ("s", 0.0, "positive"),
        ("Y", np.ones((5, 3)), "diagonal"),
        ("C", np.full((5, 3), np.nan), "non-finite"),
    ],
)
def test_value_errors(name, value, text):
    kw = _good_inputs()
    kw[name] = value
    with pytest.raises(ValueError, match=text):
        refine_rotation(**kw)


def _nn_case(n_data: int, n_query: int) -> tuple[np.ndarray, np.ndarray]:
    """Clustered, planar-ish clouds like object segments, and queries around them."""
    rng = np.random.default_rng(n_data)
    data = rng.normal(size=(n_data, 3)) * [0.05, 0.03, 0.004] + [0.1, -0.2, 0.6]
    return data, rng.normal(size=(n_query, 3)) * 0.05 + [0.1, -0.2, 0.6]


@pytest.mark.parametrize("n_data, n_query", [(500, 512), (1500, 500), (37, 5)])
def test_nearest_neighbours_match_brute_force(n_data, n_query):
    """GAR's nearest-neighbour search (pykdtree) against a brute-force distance matrix and scipy's cKDTree."""
    from scipy.spatial import cKDTree

    from rotenv.pipeline.gar import _NearestNeighbours

    data, queries = _nn_case(n_data, n_query)
    full = np.linalg.norm(queries[:, None, :] - data[None, :, :], axis=2)
    d, i = _NearestNeighbours(data).query(queries)
    np.testing.assert_array_equal(i, full.argmin(axis=1))
    np.testing.assert_allclose(d, full.min(axis=1), rtol=1e-12, atol=1e-15)
    d_ck, i_ck = cKDTree(data).query(queries)
    np.testing.assert_array_equal(i, i_ck)
    np.testing.assert_allclose(d, d_ck, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_nearest_neighbours_same_on_one_thread():
    """pykdtree splits its queries over OpenMP threads (OMP_NUM_THREADS, read at start-up, as a sweep's
    workers set it): processes on one and on two threads find the same neighbours and bit-identical
    distances as this one."""
    import subprocess
    import sys

    from rotenv.pipeline.gar import _NearestNeighbours

    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from test_gar import _nn_case; "
            "from rotenv.pipeline.gar import _NearestNeighbours; d, i = _NearestNeighbours(_nn_case(1500, 500)[0])"
            ".query(_nn_case(1500, 500)[1]); sys.stdout.write(np.hstack([d, i]).tobytes().hex())")
    d, i = _NearestNeighbours(_nn_case(1500, 500)[0]).query(_nn_case(1500, 500)[1])
    for threads in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True,
                             text=True, check=True, env={**os.environ, "OMP_NUM_THREADS": threads}).stdout
        np.testing.assert_array_equal(np.frombuffer(bytes.fromhex(out)), np.hstack([d, i]), err_msg=threads)


ALPHA = 0.5


@pytest.fixture(scope="module")
def bias_rows():
    from helpers import make_env, sweep_rows  # here, not at the top: a subprocess imports this module alone

    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": ALPHA}, gar=True)
    rows = sweep_rows(env, seeds=(0, 1))
    env.close()
    return rows


@pytest.mark.slow
def test_gar_lowers_prior_bias_tilt_and_does_not_hurt_on_average(bias_rows):
    pitch = [x for x in bias_rows if x["axis"] == "pitch"]
    before = np.mean([x["icp_c_deg"] for x in pitch])
    after = np.mean([x["gar_icp_c_deg"] for x in pitch])
    assert after < 0.8 * before, (before, after)
    for axis in ("roll", "yaw"):
        r = [x for x in bias_rows if x["axis"] == axis]
        assert np.mean([x["gar_icp_c_deg"] for x in r]) <= np.mean([x["icp_c_deg"] for x in r]) + 0.5, axis
