"""Benchmark of Gravity-Aware Refinement: rotenv.pipeline.gar.refine_rotation against a naive dense autograd loop.

Run ``python benchmarks/bench_gar.py`` (``--help`` for options). Objects: asymmetric boxes with an
off-centre bump, ~2000 canonical points each, observed as a partial (camera-facing) noisy view of ~2000
points, starting 10-15 deg off, with the true gravity direction. Reports the median wall time per object of
``refine_rotation`` (median over ``reps`` repetitions, then over objects) and the time of the naive loop of
docs/metrics.md (dense ``torch.cdist`` Chamfer + gravity term, axis-angle parameter, Adam), once per
object, plus both solutions' exact full-point loss.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from rotenv.pipeline.gar import GARConfig, gar_loss, refine_rotation
from rotenv.metrics.pointcloud import sample_surface


def _make_objects(n_objects: int, n_canonical: int, n_observed: int, seed: int) -> list[dict]:
    """Objects as dicts of R0, t, s, C, Y, g (see rotenv.pipeline.gar.refine_rotation for shapes and frames)."""
    rng = np.random.default_rng(seed)
    objects = []
    for k in range(n_objects):
        body = trimesh.creation.box(extents=(1.0, rng.uniform(0.4, 0.8), rng.uniform(0.2, 0.5)))
        knob = trimesh.creation.box(extents=(0.3, 0.2, 0.2))
        knob.apply_translation((rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), 0.2))
        mesh = trimesh.util.concatenate([body, knob])
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        mesh.apply_scale(1.0 / mesh.extents.max())
        C = sample_surface(mesh, n_canonical, seed=seed + k)
        # an upright object under a camera pitched down 20-60 deg, random yaw
        R_cam_world = Rotation.from_euler("x", -np.pi / 2 - rng.uniform(0.35, 1.05)).as_matrix()
        R_true = R_cam_world @ Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
        g = R_cam_world @ np.array([0.0, 0.0, -1.0])
        t = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.0)])
        s = float(rng.uniform(0.1, 0.3))
        pts, face = trimesh.sample.sample_surface(mesh, 4 * n_observed, seed=seed + 100 + k)
        X = s * np.asarray(pts) @ R_true.T + t
        facing = np.einsum("ij,ij->i", mesh.face_normals[face] @ R_true.T, X) < 0  # camera-facing side
        X = X[facing][:n_observed]
        Y = X + rng.normal(scale=0.001, size=X.shape)  # 1 mm depth noise
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R0 = Rotation.from_rotvec(np.radians(rng.uniform(10.0, 15.0)) * axis).as_matrix() @ R_true
        objects.append(dict(R=R0, t=t, s=s, C=C, Y=Y, g=g))
    return objects


def _naive_refine(R, t, s, C, Y, g, lambda_grav: float, steps: int, lr: float = 0.01) -> np.ndarray:
    """Dense torch.cdist Chamfer + gravity term on all points, axis-angle around R, Adam; returns R."""
    import torch  # heavy optional dependency: pip install "rotenv[test]" (torch==2.13.0, CPU)

    dt = torch.float64
    R0 = torch.tensor(R, dtype=dt)
    Ct, Yt, tt, gt = (torch.tensor(a, dtype=dt) for a in (C, Y, t, g))
    diag = torch.linalg.norm(Yt.max(0).values - Yt.min(0).values)
    w = torch.zeros(3, dtype=dt, requires_grad=True)
    opt = torch.optim.Adam([w], lr=lr)
    zero = torch.zeros((), dtype=dt)

    def rotation(w):
        K = torch.stack([
            torch.stack([zero, -w[2], w[1]]),
            torch.stack([w[2], zero, -w[0]]),
            torch.stack([-w[1], w[0], zero]),
        ])
        return torch.linalg.matrix_exp(K) @ R0

    for _ in range(steps):
        opt.zero_grad()
        Rw = rotation(w)
        D = torch.cdist(s * Ct @ Rw.T + tt, Yt)
        cd = 0.5 * (D.min(dim=1).values.mean() + D.min(dim=0).values.mean())
        loss = cd / diag + lambda_grav * (1.0 - (Rw[:, 2] @ gt) ** 2)
        loss.backward()
        opt.step()
    with torch.no_grad():
        return rotation(w).numpy()


def main(
    n_objects: int = 5,
    reps: int = 20,
    n_canonical: int = 2000,
    n_observed: int = 2000,
    naive_steps: int = 100,
    run_naive: bool = True,
    config: GARConfig = GARConfig(),
    seed: int = 0,
    verbose: bool = True,
) -> dict:
    """Time refine_rotation (and the naive loop); return the numbers, milliseconds per object.

    Returns a dict with ``fast_ms_per_object`` (median over objects of each object's median over
    ``reps``), ``fast_ms_each`` (per object), ``fast_iterations``, ``fast_loss`` and ``start_loss``
    (exact full-point GAR loss per object), and, when ``run_naive``, ``naive_ms_per_object`` (median over
    objects, one run each), ``naive_ms_each``, ``naive_loss`` and ``speedup``; plus the settings.
    """
    objects = _make_objects(n_objects, n_canonical, n_observed, seed)
    lam = config.lambda_grav
    out: dict = dict(
        n_objects=n_objects, reps=reps, n_canonical=n_canonical,
        n_observed=[len(o["Y"]) for o in objects], n_points=config.n_points, lambda_grav=lam,
    )
    fast_ms, iters, fast_loss, start_loss = [], [], [], []
    for obj in objects:
        refine_rotation(**obj, config=config)  # warm-up
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = refine_rotation(**obj, config=config)
            times.append(time.perf_counter() - t0)
        fast_ms.append(1e3 * float(np.median(times)))
        iters.append(res.iterations)
        fast_loss.append(gar_loss(res.R, obj["t"], obj["s"], obj["C"], obj["Y"], obj["g"], lam))
        start_loss.append(gar_loss(**obj, lambda_grav=lam))
    out.update(fast_ms_per_object=float(np.median(fast_ms)), fast_ms_each=fast_ms, fast_iterations=iters,
               fast_loss=fast_loss, start_loss=start_loss)
    if run_naive:
        naive_ms, naive_loss = [], []
        for obj in objects:
            t0 = time.perf_counter()
            R_naive = _naive_refine(**obj, lambda_grav=lam, steps=naive_steps)
            naive_ms.append(1e3 * (time.perf_counter() - t0))
            naive_loss.append(gar_loss(R_naive, obj["t"], obj["s"], obj["C"], obj["Y"], obj["g"], lam))
        out.update(naive_steps=naive_steps, naive_ms_per_object=float(np.median(naive_ms)),
                   naive_ms_each=naive_ms, naive_loss=naive_loss,
                   speedup=float(np.median(naive_ms) / np.median(fast_ms)))
    if verbose:
        _print(out)
    return out


def _print(out: dict) -> None:
    print(f"GAR benchmark: {out['n_objects']} objects, {out['n_canonical']} canonical points, "
          f"{min(out['n_observed'])}-{max(out['n_observed'])} observed points, n_points={out['n_points']}, "
          f"lambda_grav={out['lambda_grav']}")
    naive = "naive_ms_each" in out
    print("object   fast ms (median of %d)  iters   loss start -> fast%s" % (
        out["reps"], "   naive ms (%d Adam steps)  naive loss" % out["naive_steps"] if naive else ""))
    for k in range(out["n_objects"]):
        line = "%6d   %22.2f  %5d   %.5f -> %.5f" % (
            k, out["fast_ms_each"][k], out["fast_iterations"][k], out["start_loss"][k], out["fast_loss"][k])
        if naive:
            line += "   %24.0f  %.5f" % (out["naive_ms_each"][k], out["naive_loss"][k])
        print(line)
    print("refine_rotation: %.2f ms per object (median)" % out["fast_ms_per_object"])
    if naive:
        print("naive torch loop: %.0f ms per object (median); speed-up x%.0f"
              % (out["naive_ms_per_object"], out["speedup"]))


def _parse(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=5)
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--naive-steps", type=int, default=100)
    p.add_argument("--no-naive", action="store_true", help="skip the (slow, ~20 s) naive torch loop")
    p.add_argument("--n-points", type=int, default=GARConfig().n_points)
    p.add_argument("--lambda-grav", type=float, default=GARConfig().lambda_grav)
    a = p.parse_args(argv)
    return dict(n_objects=a.objects, reps=a.reps, naive_steps=a.naive_steps, run_naive=not a.no_naive,
                config=GARConfig(n_points=a.n_points, lambda_grav=a.lambda_grav))


if __name__ == "__main__":
    main(**_parse())
