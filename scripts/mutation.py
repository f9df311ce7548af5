"""Named-fault mutation check: does the test suite catch the bugs it is meant to catch?

Each :class:`Fault` is a small, exact source edit (search / replace, each search text found exactly once)
that reproduces a bug a user would care about (gravity sign, the camera-motion compensation transposed, ...).
For every fault the runner

1. copies the working tree (tracked and untracked, not ignored files: uncommitted changes are tested too)
   into a temporary folder -- the repository itself is never written;
2. applies the fault's edits to the copy;
3. runs pytest in the copy on the fault's own test files plus :data:`DEFAULT_TESTS`, with ``rotenv`` (and the
   folders it maps: ``agents/``, ``robots/``, ``scenes/``) imported from the copy, in the test process and in
   every subprocess it starts (a ``sitecustomize`` on ``PYTHONPATH`` puts a finder for the copy in front of
   the editable install's link tree);
4. records the fault as killed when a test fails that passed on the unmutated copy (the baseline run).

The copies are deleted on exit, on Ctrl-C and on SIGTERM; a running pytest is ended with its process group.

Usage (from the repository root, with the project's environment)::

    .venv/bin/python scripts/mutation.py                 # every fault -> runs/mutation/{table.md,results.json}
    .venv/bin/python scripts/mutation.py --list          # the faults and the tests each one runs
    .venv/bin/python scripts/mutation.py --only gravity_sign,alpha_scale
    .venv/bin/python scripts/mutation.py --full          # the whole suite for every fault (slow)
    .venv/bin/python scripts/mutation.py --check         # only check that every fault still applies

Exit status: 0 when every fault run was killed, 1 when one survived (or timed out, or its edit no longer
applies), 2 for bad arguments or a broken setup. See docs/testing.md.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Edit:
    """Replace ``find`` (which must occur exactly once in ``path``, relative to the repository) by ``replace``."""

    path: str
    find: str
    replace: str


@dataclass(frozen=True)
class Fault:
    """A named bug: its edits, what it breaks, and the test files (or node ids) that should catch it."""

    name: str
    what: str
    edits: tuple[Edit, ...]
    tests: tuple[str, ...]


#: Run for every fault besides the fault's own tests: fast files touching the env, metrics and conventions.
DEFAULT_TESTS = (
    "tests/test_so3.py",
    "tests/test_camera.py",
    "tests/metrics/test_layout.py",
    "tests/metrics/test_pointcloud.py",
    "tests/evaluation/test_visibility.py",
    "tests/protocols/test_camera.py",
    "tests/envs/test_rotation_env.py",
    "tests/evaluation/test_pair.py::test_compare_views_zero_for_layouts_that_follow_the_camera",
    "tests/evaluation/test_pair.py::test_compare_views_stuck_layout_scores_the_camera_rotation",
    "tests/evaluation/test_pair.py::test_compare_views_accuracy_and_gar_channels",
    "tests/evaluation/test_pair.py::test_compare_views_invalid_and_padded_slots_are_nan",
    "tests/evaluation/test_pair.py::test_compare_views_pen_rate_delta_is_current_minus_reference",
    "tests/evaluation/test_pair.py::test_scene_depth_errors_analytic",
    "tests/pipeline/test_pipeline.py::test_pipeline_geometric_on_a_planar_patch",
    "tests/pipeline/test_pipeline.py::test_pipeline_only_mask_and_a_failing_depth_source",
    "tests/pipeline/test_pipeline.py::test_pipeline_gar_returns_a_rotation_that_honours_gravity",
    "tests/recon/test_reference.py::test_oracle_returns_the_truth_as_copies",
    "tests/recon/test_reference.py::test_prior_bias_lags_alpha_of_the_camera_rotation",
    "tests/envs/test_overlay.py::test_draw_layouts_draws_the_boxes_where_the_layouts_project",
    "tests/sim/test_assets.py",
    "tests/agents/test_bench.py",
    "tests/agents/test_study.py",
)

_ENV = "rotenv/envs/franka.py"
_EVAL = "rotenv/evaluation/pair.py"
_LAYOUT = "rotenv/metrics/layout.py"
_PHYS = "rotenv/metrics/physics.py"
_CAM = "rotenv/camera.py"

FAULTS: tuple[Fault, ...] = (
    # --- the faults named in issue 13 -------------------------------------------------------------------------
    Fault("gravity_sign", "world gravity +z instead of -z (obs['gravity'] and GAR's g point up)",
          (Edit(_ENV, "G_WORLD = np.array([0.0, 0.0, -1.0])", "G_WORLD = np.array([0.0, 0.0, 1.0])"),),
          ("tests/envs/test_franka.py", "tests/envs/test_rotation_env.py", "tests/pipeline/test_gar.py")),
    Fault("gravity_frame_reference", "the reference view's gravity g_0 given in every view (g_a = g_0)",
          (Edit(_ENV, "motion.R_world_cam.T @ G_WORLD",
                "(motion.R_world_cam @ motion.R_cur_ref).T @ G_WORLD"),),
          ("tests/envs/test_franka.py", "tests/envs/test_rotation_env.py", "tests/pipeline/test_gar.py")),
    Fault("gravity_frame_transposed", "g_a = R_a^T g_0 instead of R_a g_0",
          (Edit(_ENV, "motion.R_world_cam.T @ G_WORLD",
                "motion.R_cur_ref.T @ motion.R_cur_ref.T @ motion.R_world_cam.T @ G_WORLD"),),
          ("tests/envs/test_franka.py", "tests/envs/test_rotation_env.py", "tests/pipeline/test_gar.py")),
    Fault("alpha_scale", "prior_bias follows 1 - 0.97 alpha of the camera rotation (alpha off by 3 %)",
          (Edit("rotenv/recon/reference.py", "bias = so3.exp(-self.alpha * so3.log(privileged.R_cur_ref))",
                "bias = so3.exp(-(0.97 * self.alpha) * so3.log(privileged.R_cur_ref))"),),
          ("tests/recon/test_reference.py", "tests/protocols/test_homography.py", "tests/evaluation/test_pair.py",
           "tests/reporting/test_report.py")),
    Fault("icp_pairing", "ICP-C subsamples the rotated view's cloud with other indices than the reference's",
          (Edit(_EVAL, 'out["icp_c_deg"][i] = lm.icp_c_deg(_icp_sub(X0), _icp_sub(Xa0),',
                'out["icp_c_deg"][i] = lm.icp_c_deg(_icp_sub(X0), subsample(Xa0, ICP_POINTS, seed=1),'),),
          ("tests/evaluation/test_pair.py", "tests/recon/test_reference.py", "tests/metrics/test_canonical.py")),
    Fault("R_a_transposed", "to_reference_frame undoes the camera motion with R_a instead of R_a^T",
          (Edit(_LAYOUT, "return (p - t) @ np.asarray(R_rot_ref, dtype=np.float64)\n",
                "return (p - t) @ np.asarray(R_rot_ref, dtype=np.float64).T\n"),),
          ("tests/metrics/test_layout.py", "tests/evaluation/test_pair.py", "tests/recon/test_reference.py",
           "tests/metrics/test_canonical.py")),
    Fault("depth_scale", "the 'gt' depth source returns the true depth scaled by 1.01",
          (Edit("rotenv/depth/truth.py",
                'return PointMap.from_depth(true_depth(privileged, f"depth source {self.name!r}"), observation.K)',
                'return PointMap.from_depth(true_depth(privileged, f"depth source {self.name!r}") * np.float32(1.01), '
                'observation.K)'),),
          ("tests/depth/test_truth.py", "tests/depth/test_sensor.py", "tests/pipeline/test_pipeline.py",
           "tests/metrics/test_mde.py")),
    Fault("backproject_scale", "camera.backproject scales the depth by 1.01",
          (Edit(_CAM, "z = depth_m.astype(np.float32)\n", "z = depth_m.astype(np.float32) * np.float32(1.01)\n"),),
          ("tests/test_camera.py", "tests/depth/test_truth.py", "tests/depth/test_sensor.py",
           "tests/metrics/test_mde.py")),
    Fault("pen_threshold_flip", "PenRate counts the pairs below the threshold instead of above it",
          (Edit(_PHYS, "hits += hull_penetration_depth_m(hulls[i], hulls[j]) > threshold * L",
                "hits += hull_penetration_depth_m(hulls[i], hulls[j]) < threshold * L"),),
          ("tests/metrics/test_physics.py",)),
    Fault("pen_depth_sign", "the penetration depth's face-axis separation taken with the wrong sign",
          (Edit(_PHYS, "g = A.offsets[fa] - (B.vertices @ A.normals[fa].T).min(axis=0)",
                "g = (B.vertices @ A.normals[fa].T).min(axis=0) - A.offsets[fa]"),),
          ("tests/metrics/test_physics.py",)),
    Fault("pen_delta_sign", "pen_rate_delta = reference - current instead of current - reference",
          (Edit(_EVAL, 'scene["pen_rate_delta"] = scene["pen_rate"] - scene["pen_rate_ref"]',
                'scene["pen_rate_delta"] = scene["pen_rate_ref"] - scene["pen_rate"]'),),
          ("tests/metrics/test_physics.py", "tests/evaluation/test_pair.py")),
    # --- further faults judged important ----------------------------------------------------------------------
    Fault("homography_H_transposed", "the crop homography uses R_a instead of R_a^T (H = K_s R_a K_t^-1)",
          (Edit("rotenv/protocols/crop.py", "return _K(K_s) @ np.asarray(R_a, dtype=np.float64).T @ np.linalg.inv(_K(K_t))",
                "return _K(K_s) @ np.asarray(R_a, dtype=np.float64) @ np.linalg.inv(_K(K_t))"),),
          ("tests/protocols/test_crop.py", "tests/protocols/test_check.py", "tests/protocols/test_homography.py")),
    Fault("visibility_border_off_by_one", "the truncation band is border_px wide instead of border_px + 1",
          (Edit("rotenv/evaluation/visibility.py", "edge[: b + 1, :] = edge[-(b + 1) :, :] = True", "edge[: b, :] = edge[-b :, :] = True"),
           Edit("rotenv/evaluation/visibility.py", "edge[:, : b + 1] = edge[:, -(b + 1) :] = True", "edge[:, : b] = edge[:, -b :] = True")),
          ("tests/evaluation/test_visibility.py",)),
    Fault("gar_gravity_dropped", "GAR's optimiser runs with lambda_grav = 0 whatever its config",
          (Edit("rotenv/pipeline/gar.py", "self.g, self.lam, self.diag = g, float(cfg.lambda_grav), diag",
                "self.g, self.lam, self.diag = g, 0.0, diag"),),
          ("tests/pipeline/test_gar.py",)),
    Fault("geometric_x_sign", "geometric's canonical X points to image left (sign test flipped)",
          (Edit("rotenv/recon/geometric.py", "if x[0] < 0:", "if x[0] > 0:"),),
          ("tests/recon/test_geometric.py", "tests/metrics/test_canonical.py", "tests/pipeline/test_pipeline.py")),
    Fault("reward_invalid_as_zero", "the reward averages over every slot, invalid objects counted as 0",
          (Edit("rotenv/evaluation/evaluator.py",
                'v = np.asarray(info[name], dtype=np.float64)[np.asarray(info["valid"], dtype=bool)]\n'
                '    v = v[np.isfinite(v)]\n',
                'v = np.nan_to_num(np.asarray(info[name], dtype=np.float64))\n'),),
          ("tests/envs/test_rotation_env.py", "tests/evaluation/test_evaluator.py", "tests/envs/test_wrappers.py")),
    Fault("rot_err_uncompensated", "rot_err_deg compensates the camera with R_a instead of R_a^T",
          (Edit(_LAYOUT, "return so3.angle_deg(R0.T @ (Rc.T @ Ra))", "return so3.angle_deg(R0.T @ (Rc @ Ra))"),),
          ("tests/metrics/test_layout.py", "tests/evaluation/test_pair.py", "tests/recon/test_reference.py")),
    Fault("trans_drift_uncompensated", "trans_drift compensates the camera with R_a instead of R_a^T",
          (Edit(_LAYOUT, "back = np.asarray(R_rot_ref, dtype=np.float64).T @ (ta - tc)",
                "back = np.asarray(R_rot_ref, dtype=np.float64) @ (ta - tc)"),),
          ("tests/metrics/test_layout.py", "tests/evaluation/test_pair.py", "tests/recon/test_reference.py")),
    Fault("tilt_axis_row", "tilt_err_deg compares rows R[2] instead of the upright axes R e_z",
          (Edit(_EVAL, "return so3.vector_angle_deg(R_pred[:, 2], R_true[:, 2])",
                "return so3.vector_angle_deg(R_pred[2], R_true[2])"),),
          ("tests/evaluation/test_pair.py",)),
    Fault("principal_point_half_pixel", "from_fovy puts the principal point at W/2, H/2 (not (W-1)/2, (H-1)/2)",
          (Edit(_CAM, "return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)",
                "return cls(f, f, width / 2.0, height / 2.0, width, height)"),),
          ("tests/test_camera.py", "tests/sim/test_scene.py", "tests/protocols/test_crop.py",
           "tests/protocols/test_check.py", "tests/protocols/test_homography.py")),
    Fault("euler_extrinsic", "several-axis actions compose extrinsically (zxy) instead of intrinsically (ZXY)",
          (Edit(_CAM, 'Rotation.from_euler("ZXY", [roll, pitch, yaw])', 'Rotation.from_euler("zxy", [roll, pitch, yaw])'),),
          ("tests/test_camera.py", "tests/test_so3.py")),
    Fault("noise_unseeded", "the per-view sensor-noise generator is seeded from the OS, not the episode",
          (Edit("rotenv/envs/rotation_env.py", "return np.random.default_rng([int(noise_seed), *bits.tolist()])",
                "return np.random.default_rng()"),),
          ("tests/envs/test_rotation_env.py", "tests/agents/test_sweep.py")),
    Fault("overlay_reference_not_carried", "the overlay draws the reference layout with R_a^T instead of R_a",
          (Edit("rotenv/envs/overlay.py", "_corners(ref.objects[i]) @ R_cur_ref.T + t_cur_ref",
                "_corners(ref.objects[i]) @ R_cur_ref + t_cur_ref"),),
          ("tests/envs/test_overlay.py",)),
    Fault("chamfer_squared", "the Chamfer distance averages squared distances",
          (Edit("rotenv/metrics/pointcloud.py", "return float(0.5 * (d_ab.mean() + d_ba.mean()))",
                "return float(0.5 * ((d_ab ** 2).mean() + (d_ba ** 2).mean()))"),),
          ("tests/pipeline/test_gar.py", "tests/metrics/test_mde.py", "tests/metrics/test_pointcloud.py")),
    Fault("findings_ignore_interval", "a finding reproduces on the sign of the change alone, whatever its interval",
          (Edit("rotenv/reporting/findings.py", "    if not d.excludes_zero():",
                "    if not np.isfinite(d.estimate) or d.estimate == 0:"),
           Edit("rotenv/reporting/findings.py", "    return (d.low > 0) == (sign > 0)",
                "    return (d.estimate > 0) == (sign > 0)"),),
          ("tests/reporting/test_findings.py",)),
)


# ------------------------------------------------------------------------------------------------- the tree copy

#: Put in the copy as ``_mutation_site/sitecustomize.py``: Python imports it at start-up after the ``.pth``
#: files (so after the editable install, setuptools' strict link tree, is on ``sys.path``) and puts a finder for
#: the copy first in ``sys.meta_path``: it answers for the mapped packages before ``sys.path`` is searched.
_SITECUSTOMIZE = '''\
import importlib.machinery as _m, importlib.util as _u, os as _os, sys as _sys

_MAP = {MAPPING!r}


class _MutationCopyFinder:
    """Import the mapped packages (and everything below them) from the mutation copy."""

    @classmethod
    def find_spec(cls, fullname, path=None, target=None):
        folder = _MAP.get(fullname)
        if folder is not None:
            init = _os.path.join(folder, "__init__.py")
            if _os.path.exists(init):
                return _u.spec_from_file_location(fullname, init, submodule_search_locations=[folder])
            spec = _m.ModuleSpec(fullname, None, is_package=True)
            spec.submodule_search_locations = [folder]
            return spec
        if any(fullname.startswith(k + ".") for k in _MAP):
            parent = _sys.modules.get(fullname.rpartition(".")[0])
            where = list(getattr(parent, "__path__", None) or path or [])
            return _m.PathFinder.find_spec(fullname, where)
        return None


_sys.meta_path.insert(0, _MutationCopyFinder)
'''


def package_map(root: Path) -> dict[str, str]:
    """Import name -> folder in ``root`` for the packages ``pyproject.toml`` maps (``package-dir``)."""
    try:
        import tomllib  # Python >= 3.11
        data = tomllib.loads((root / "pyproject.toml").read_text())
        dirs = data.get("tool", {}).get("setuptools", {}).get("package-dir", {})
    except ImportError:
        dirs = {}
    dirs = dirs or {"rotenv": "rotenv", "rotenv.agents": "agents", "rotenv.robots": "robots", "rotenv.scenes": "scenes"}
    return {name: str((root / folder).resolve()) for name, folder in dirs.items()}


def tree_files(repo: Path) -> list[str]:
    """The working tree's files as git sees them: tracked (as they are on disk) and untracked, not ignored."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=repo,
                         check=True, capture_output=True).stdout.decode()
    return sorted({p for p in out.split("\0") if p and (repo / p).is_file()})


def dirty_files(repo: Path) -> list[str]:
    out = subprocess.run(["git", "status", "--porcelain"], cwd=repo, check=True, capture_output=True, text=True)
    return [line[3:] for line in out.stdout.splitlines() if line.strip()]


def copy_tree(repo: Path, dest: Path) -> Path:
    """Copy the working tree into ``dest`` and add the import redirection; returns the folder for PYTHONPATH."""
    for rel in tree_files(repo):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(repo / rel, target)
    site = dest / "_mutation_site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_SITECUSTOMIZE.replace("{MAPPING!r}", repr(package_map(dest))))
    return site


class FaultStale(Exception):
    """A fault's search text is missing or ambiguous: the code changed and the fault must be updated."""


def apply_fault(root: Path, fault: Fault) -> None:
    """Apply every edit of ``fault`` to the tree at ``root`` (a copy); FaultStale if one does not apply."""
    texts: dict[str, str] = {}
    for e in fault.edits:
        path = root / e.path
        if e.path not in texts:
            if not path.is_file():
                raise FaultStale(f"{e.path} does not exist")
            texts[e.path] = path.read_text()
        n = texts[e.path].count(e.find)
        if n != 1:
            raise FaultStale(f"{e.path}: the text to replace occurs {n} times (expected once): {e.find.strip()!r}")
        texts[e.path] = texts[e.path].replace(e.find, e.replace)
    for rel, text in texts.items():
        (root / rel).write_text(text)


# ------------------------------------------------------------------------------------------------ running pytest

@dataclass
class RunResult:
    failed: list[str] = field(default_factory=list)  # node ids that failed or errored
    passed: int = 0
    timed_out: bool = False
    seconds: float = 0.0
    returncode: int = 0
    tail: str = ""


_CHILD: subprocess.Popen | None = None


def _end_child() -> None:
    """End the running pytest and everything it started (its own process group)."""
    p = _CHILD
    if p is None or p.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        try:
            p.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _node_id(root: Path, classname: str, name: str) -> str:
    """pytest's node id from a JUnit test case (``tests.test_x.TestY``, ``test_z[p]``)."""
    parts = classname.split(".")
    for k in range(len(parts), 0, -1):
        mod = Path(*parts[:k]).with_suffix(".py")
        if (root / mod).is_file():
            return "::".join([mod.as_posix(), *parts[k:], name])
    return f"{classname}::{name}"


def run_pytest(root: Path, site: Path, tests: list[str], timeout_s: float, extra: list[str]) -> RunResult:
    global _CHILD
    xml = root / "_mutation_junit.xml"
    xml.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
           "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={xml}", *extra, *tests]
    t0 = time.monotonic()
    log = root / "_mutation_pytest.log"
    with open(log, "w") as fh:
        _CHILD = subprocess.Popen(cmd, cwd=root, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        res = RunResult()
        try:
            res.returncode = _CHILD.wait(timeout_s)
        except subprocess.TimeoutExpired:
            res.timed_out = True
            _end_child()
            res.returncode = -1
        finally:
            _end_child()
            _CHILD = None
    res.seconds = time.monotonic() - t0
    res.tail = log.read_text(errors="replace")[-3000:]
    if xml.is_file():
        for case in ET.parse(xml).getroot().iter("testcase"):
            bad = case.find("failure") is not None or case.find("error") is not None
            if bad:
                res.failed.append(_node_id(root, case.get("classname", ""), case.get("name", "")))
            elif case.find("skipped") is None:
                res.passed += 1
    elif res.returncode not in (0, 5) and not res.timed_out:
        res.failed.append("(pytest ended before writing its report: collection or start-up error)")
    return res


def redirect_ok(root: Path, site: Path) -> str | None:
    """None if ``import rotenv`` (and ``rotenv.agents``) in a child process comes from ``root``; else why not."""
    env = {**os.environ, "PYTHONPATH": str(site)}
    code = "import rotenv, rotenv.agents, rotenv.metrics.layout as m; print(rotenv.__file__); print(rotenv.agents.__file__); print(m.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tempfile.gettempdir(), env=env, capture_output=True, text=True)
    if out.returncode != 0:
        return f"importing rotenv in the copy failed: {out.stderr.strip().splitlines()[-1:]}"
    for line in out.stdout.split():
        if not Path(line).resolve().is_relative_to(root.resolve()):
            return f"a module was imported from {line}, not from the copy {root}"
    return None


# ---------------------------------------------------------------------------------------------------- the report

@dataclass
class FaultResult:
    name: str
    what: str
    status: str  # killed | SURVIVED | TIMEOUT | STALE
    failed: list[str]
    expected_hit: bool
    seconds: float
    ran: int
    note: str = ""


def _short(node: str) -> str:
    return node.removeprefix("tests/")


def table_md(results: list[FaultResult], header: str) -> str:
    lines = [header, "", "| fault | killed? | tests that failed | s |", "| --- | --- | --- | --- |"]
    for r in results:
        shown = ", ".join(f"`{_short(n)}`" for n in r.failed[:4])
        if len(r.failed) > 4:
            shown += f" (+{len(r.failed) - 4} more)"
        if r.note:
            shown = (shown + "; " if shown else "") + r.note
        status = r.status + ("" if r.status != "killed" or r.expected_hit else " (not by its own tests)")
        lines.append(f"| `{r.name}`: {r.what} | {status} | {shown or '-'} | {r.seconds:.0f} |")
    killed = sum(r.status == "killed" for r in results)
    lines += ["", f"{killed} of {len(results)} faults killed."]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------------ the CLI

def _select(names: str | None) -> list[Fault]:
    if not names:
        return list(FAULTS)
    known = {f.name: f for f in FAULTS}
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in known]
    if unknown:
        print(f"mutation: unknown fault(s) {', '.join(unknown)} in --only; known: {', '.join(known)}", file=sys.stderr)
        raise SystemExit(2)
    return [known[n] for n in chosen]


def _tests_for(fault: Fault, root: Path, full: bool) -> tuple[list[str], list[str]]:
    """(test paths to run, the fault's test paths that do not exist in the tree)."""
    if full:
        return ["tests"], []
    wanted = list(dict.fromkeys([*fault.tests, *DEFAULT_TESTS]))
    missing = [t for t in wanted if not (root / t.split("::")[0]).exists()]
    return [t for t in wanted if t not in missing], missing


def _on_signal(signum, frame):  # noqa: ARG001
    """SIGTERM / SIGINT / SIGHUP: unwind through the cleanup (end pytest, delete the copies)."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Apply named faults to a copy of the tree and see which tests catch them.")
    ap.add_argument("--only", help="comma-separated fault names (default: all; --list shows them)")
    ap.add_argument("--list", action="store_true", help="list the faults and their tests, run nothing")
    ap.add_argument("--check", action="store_true", help="only check that every fault applies to the tree")
    ap.add_argument("--full", action="store_true", help="run the whole suite for every fault (slow)")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per fault run (default 300)")
    ap.add_argument("--baseline-timeout", type=float, default=1200.0,
                    help="seconds for the baseline run, every fault's tests at once (default 1200)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run on the unmutated copy")
    ap.add_argument("--out", default="runs/mutation", help="folder for table.md and results.json")
    ap.add_argument("--pytest-args", default="", help="extra pytest arguments, e.g. '-x' or \"-m 'not slow'\"")
    args = ap.parse_args(argv)
    for name in ("timeout", "baseline_timeout"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')} must be a positive number of seconds, got {getattr(args, name)}")
    faults = _select(args.only)

    if args.list:
        for f in faults:
            print(f"{f.name:30s} {f.what}\n{'':30s} files: {', '.join(sorted({e.path for e in f.edits}))}\n"
                  f"{'':30s} tests: {', '.join(f.tests)} + default")
        print(f"default tests: {', '.join(DEFAULT_TESTS)}")
        return 0

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):  # SIGINT too: a background job inherits it ignored
        signal.signal(sig, _on_signal)
    dirty = dirty_files(REPO)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    state = f"HEAD {head}" + (f" + {len(dirty)} uncommitted file(s)" if dirty else " (clean tree)")
    results: list[FaultResult] = []
    extra = args.pytest_args.split() if args.pytest_args else []
    status = 0
    t_start = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="rotenv-mutation-") as tmp:
            tmp = Path(tmp)
            if args.check:
                for f in faults:
                    root = tmp / f.name
                    copy_tree(REPO, root)
                    try:
                        apply_fault(root, f)
                        print(f"ok     {f.name}")
                    except FaultStale as e:
                        print(f"STALE  {f.name}: {e}")
                        status = 1
                return status

            base_root = tmp / "_baseline"
            site = copy_tree(REPO, base_root)
            why = redirect_ok(base_root, site)
            if why:
                print(f"mutation: cannot run the tests on a copy of the tree: {why}", file=sys.stderr)
                return 2
            baseline_failed: set[str] = set()
            if not args.no_baseline:
                union = ["tests"] if args.full else list(dict.fromkeys(
                    t for f in faults for t in _tests_for(f, base_root, False)[0]))
                print(f"[mutation] baseline: {len(union)} test path(s) on the unmutated copy ({state})", flush=True)
                base = run_pytest(base_root, site, union, args.baseline_timeout, extra)
                baseline_failed = set(base.failed)
                print(f"[mutation] baseline: {base.passed} passed, {len(base.failed)} failed in {base.seconds:.0f} s",
                      flush=True)
                if base.timed_out:
                    print(f"mutation: the baseline run timed out after {args.baseline_timeout:.0f} s; raise "
                          "--baseline-timeout (or run --no-baseline)", file=sys.stderr)
                    return 2
                for n in sorted(baseline_failed):
                    print(f"[mutation]   fails without any fault (ignored below): {n}", flush=True)
            shutil.rmtree(base_root)

            for k, f in enumerate(faults, 1):
                root = tmp / f.name
                site = copy_tree(REPO, root)
                tests, missing = _tests_for(f, root, args.full)
                note = f"missing test files: {', '.join(missing)}" if missing else ""
                try:
                    apply_fault(root, f)
                except FaultStale as e:
                    results.append(FaultResult(f.name, f.what, "STALE", [], False, 0.0, 0, str(e)))
                    print(f"[mutation] {k}/{len(faults)} {f.name}: STALE ({e})", flush=True)
                    shutil.rmtree(root)
                    continue
                r = run_pytest(root, site, tests, args.timeout, extra)
                new_fail = [n for n in r.failed if n not in baseline_failed]
                own = tuple(t.split("::")[0] for t in f.tests)
                hit = any(n.split("::")[0] in own or n in f.tests for n in new_fail)
                st = "killed" if new_fail else ("TIMEOUT" if r.timed_out else "SURVIVED")
                if r.timed_out:
                    note = (note + "; " if note else "") + f"timed out after {args.timeout:.0f} s"
                results.append(FaultResult(f.name, f.what, st, new_fail, hit, r.seconds, r.passed + len(r.failed), note))
                print(f"[mutation] {k}/{len(faults)} {f.name}: {st} ({len(new_fail)} failed, {r.seconds:.0f} s)", flush=True)
                shutil.rmtree(root)
    except KeyboardInterrupt:
        _end_child()
        print("\n[mutation] interrupted: copies removed, the repository was not modified", file=sys.stderr)
        status = 130
    finally:
        _end_child()
    if dirty_files(REPO) != dirty:
        print("[mutation] WARNING: the repository's git status changed during the run (not by this script: it "
              "writes only to copies)", file=sys.stderr)
    if not results:
        return status
    header = (f"Mutation check on {state}, {'whole suite' if args.full else 'each fault: its own tests + the default selection'}, "
              f"{time.monotonic() - t_start:.0f} s in all")
    md = table_md(results, header)
    out = REPO / args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(md)
    (out / "results.json").write_text(json.dumps([r.__dict__ for r in results], indent=1))
    print("\n" + md)
    print(f"[mutation] written: {out / 'table.md'}, {out / 'results.json'}")
    if status == 0 and any(r.status != "killed" for r in results):
        status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
