"""Suite-wide set-up: the headless GL environment, the ``slow`` marker, and the fixtures that test modules in
several folders share. The shared helpers (make_env, axis_action, SMALL, ...) are in tests/helpers.py,
importable in every import mode through pyproject's ``pythonpath = ["tests"]``."""
import os

import pytest

from rotenv.sim import gl_backend

# The suite renders headless whatever the caller's MUJOCO_GL (glfw, unset, a stray PYOPENGL_PLATFORM):
# set before anything imports MuJoCo, and inherited by the subprocesses the tests start.
os.environ.update(gl_backend.headless_environ())


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: a test that takes seconds to minutes (whole sweeps, training, subprocesses); "
        "deselect with -m \"not slow\" for a fast loop (docs/testing.md)")


@pytest.fixture
def registered():
    """Register test components under throw-away names; unregister them afterwards."""
    added = []

    def add(registry, name, factory, **meta):
        registry.register(name, factory, source="tests", **meta)
        added.append((registry, name))
        return name

    yield add
    for registry, name in added:
        registry.unregister(name)


@pytest.fixture
def served():
    """serve(family, name | component) -> a running server; all are shut down after the test."""
    from rotenv.remote.server import ServeConfig, make_server, serve_in_thread

    servers = []

    def start(family="reconstructor", name="oracle", component=None, port=0, **options):
        srv = make_server(ServeConfig(family, name, options, port=port), component=component)
        serve_in_thread(srv)
        servers.append(srv)
        return srv

    yield start
    for s in servers:
        s.shutdown()
        s.server_close()


@pytest.fixture(scope="session")
def sim_frames_small(tmp_path_factory):
    """The env's homography-mode reference renders of seeds 0-3 at 320x240 as a frame folder (read-only:
    a test that changes it works on a copy)."""
    from rotenv.agents.sim_frames import write_sim_frames

    d = tmp_path_factory.mktemp("frames") / "sim320"
    write_sim_frames(d, (0, 1, 2, 3), width=320, height=240)
    return d


@pytest.fixture(scope="session")
def bop_export(tmp_path_factory):
    """:func:`helpers.bop_sweep_config` exported as BOP under ``<root>/views`` (read-only: exported once for the
    export, reader and score tests)."""
    from helpers import bop_sweep_config
    from rotenv.agents.bop_export import export_bop

    root = tmp_path_factory.mktemp("bop")
    export_bop(bop_sweep_config(), root / "views", progress=False)
    return root


@pytest.fixture()
def perturbed_stage1():
    """The name of :class:`helpers.PerturbedTruth`, registered as a reconstructor for the test."""
    from helpers import PerturbedTruth
    from rotenv.registry import RECONSTRUCTORS

    RECONSTRUCTORS.register("perturbed_truth", PerturbedTruth, source="tests")
    yield "perturbed_truth"
    RECONSTRUCTORS.unregister("perturbed_truth")


@pytest.fixture(scope="session")
def drifting_view(tmp_path_factory):
    """One drifting view written by the env's ``scene_dir`` (``prior_bias`` alpha 0.5 with GAR, 3 objects, roll
    20 deg, seed 0, 320x240): ``folder`` (episode0000_view000.glb, ..._view001.glb), the reset and step ``info``
    (``info0``, ``info``), the step's ``obs``, ``motion``, ``truth``, ``K``, ``size``, the canonical ``meshes``
    and the env's ``overlay`` picture. Read-only."""
    from helpers import axis_action, make_env

    folder = tmp_path_factory.mktemp("scenes")
    env = make_env(num_objects=3, reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=True,
                   scene_dir=str(folder))
    _, info0 = env.reset(seed=0)
    obs, _, _, _, info = env.step(axis_action("roll", 20.0))
    out = dict(folder=folder, info0=info0, info=info, obs=obs, motion=env.last_camera_motion,
               truth=env.last_truth, K=env.intrinsics.K.copy(), size=env.source.image_size,
               meshes=[o.recon.canonical_mesh for o in env.last_view.objects], overlay=env.overlay_picture())
    env.close()
    return out


@pytest.fixture(scope="session")
def real_frame_folders(tmp_path_factory):
    """The real RGB-D frames (tests/data/real_rgbd) as frame folders: imported, masked by `rotenv frames masks`,
    and given as their truth the hand-fitted table (a camera pose whose world down is the table's down), so
    that ``info["gravity_err_deg"]`` is the angle to the hand-fitted table turned by the known rotation."""
    import json

    from helpers import REAL_RGBD_UNITS, hand_table_gravity, import_real_rgbd, pose_with_down
    from rotenv.io.frames import read_frame_folder
    from rotenv.segment.frame_masks import make_frame_masks

    root = tmp_path_factory.mktemp("real_frames")
    out = {}
    for name in REAL_RGBD_UNITS:
        index = import_real_rgbd(name, root / name)
        make_frame_masks(root / name)
        fr = read_frame_folder(root / name).load(0)
        d = json.loads(index.read_text())
        d["gravity_world"] = [0.0, 0.0, -1.0]
        d["frames"][0]["T_world_cam"] = pose_with_down(hand_table_gravity(fr.depth_m, fr.K, name)[0]).tolist()
        index.write_text(json.dumps(d))
        out[name] = root / name
    return out
