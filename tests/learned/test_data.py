"""The training-data writer: reserved seeds refused, deterministic shards, and stored truth that agrees with
the simulator (points on the true surfaces, extents, labels), checked against a scene rebuilt from its seed."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from gymnasium.utils import seeding

from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.learned import data as D

TINY = D.DatasetConfig(train_scenes=2, val_scenes=1, views_per_scene=2, views_per_shard=2, points_per_object=128)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    return D.write_dataset(TINY, tmp_path_factory.mktemp("ds"), progress=False)


def test_every_scene_seed_is_a_training_seed_and_splits_are_disjoint():
    for seed in (0, 1, 39):
        cfg = D.DatasetConfig(seed=seed, train_scenes=10_000, val_scenes=10_000)
        tr, va = cfg.scene_seeds("train"), cfg.scene_seeds("val")
        assert tr.min() >= D.MIN_TRAIN_SEED and va.min() >= D.MIN_TRAIN_SEED
        assert not set(tr) & set(va)
    a = set(D.DatasetConfig(seed=0, train_scenes=10_000, val_scenes=10_000).scene_seeds("val"))
    b = set(D.DatasetConfig(seed=1, train_scenes=10_000, val_scenes=10_000).scene_seeds("train"))
    assert not a & b, "dataset seeds must pick disjoint scene blocks"


def test_reserved_seeds_are_refused():
    with pytest.raises(InvalidConfigError, match="reserved for evaluation"):
        D.render_scene_views(TINY, 5)
    with pytest.raises(InvalidConfigError, match=r"\[0, 40\)"):
        D.DatasetConfig(seed=40)
    with pytest.raises(RotenvInputError, match="camera distribution"):
        D.DatasetConfig(camera="sideways")


@pytest.mark.slow
def test_shards_are_deterministic_and_resumable(tiny_dataset, tmp_path):
    again = D.write_dataset(TINY, tmp_path / "again", progress=False)
    for split in ("train", "val"):
        a, b = D.load_split(tiny_dataset, split), D.load_split(again, split)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # a rerun keeps the complete shards (same bytes) and refuses another config in the same folder
    before = {p.name: p.read_bytes() for p in again.glob("*.npz")}
    D.write_dataset(TINY, again, progress=False)
    assert before == {p.name: p.read_bytes() for p in again.glob("*.npz")}
    with pytest.raises(InvalidConfigError, match="another config"):
        D.write_dataset(D.DatasetConfig(train_scenes=3, val_scenes=1), again, progress=False)


def test_incomplete_or_missing_datasets_are_clear_errors(tmp_path):
    with pytest.raises(RotenvInputError, match="no dataset.json"):
        D.load_split(tmp_path, "train")
    (tmp_path / "dataset.json").write_text(json.dumps({"complete": False}))
    with pytest.raises(RotenvInputError, match="incomplete"):
        D.load_split(tmp_path, "train")


def _surface_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (mesh units) from each point to the mesh surface (open3d's raycasting scene)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


@pytest.mark.slow
def test_stored_truth_matches_a_scene_rebuilt_from_its_seed(tiny_dataset):
    """Every stored object point, taken into its object's canonical frame with the stored (R, t, scale), lies on
    that object's true canonical mesh (from a scene rebuilt from the seed, independently of the writer); the
    label names the object's entry and the extents are the mesh's."""
    from rotenv.sim.scene import build_scene, load_scene_spec

    meta = D.read_meta(tiny_dataset)
    d = D.load_split(tiny_dataset, "train")
    spec = load_scene_spec("tabletop")
    scenes = {}
    worst = 0.0
    assert len(d["obj_label"]) > 0
    for m in range(len(d["obj_label"])):
        seed = int(d["scene_seed"][d["obj_view"][m]])
        if seed not in scenes:
            scenes[seed] = build_scene(spec, seeding.np_random(seed)[0])
        asset = scenes[seed].objects[int(d["obj_index"][m])]
        assert meta["labels"][d["obj_label"][m]] == D.entry_name(asset.name)
        assert D.SYMMETRIES[d["obj_symmetry"][m]] == asset.symmetry
        np.testing.assert_allclose(d["obj_extent"][m], asset.canonical_mesh.extents, atol=1e-12)
        assert abs(d["obj_extent"][m].max() - 1.0) < 1e-9
        assert abs(d["obj_scale_m"][m] - asset.scale_m) < 1e-12
        R, t, s = d["obj_R_cam_obj"][m], d["obj_t_cam_m"][m], d["obj_scale_m"][m]
        local = (d["obj_points_cam"][m].astype(np.float64) - t) @ R / s
        dist = _surface_distance(asset.canonical_mesh, local) * s
        worst = max(worst, float(dist.max()))
    # measured 1.4e-7 m (float32 points at 0.4-0.7 m; the renderer's depth is linearised in float64)
    assert worst < 1e-6, f"a stored point is {worst * 1e3:.4f} mm off its object's true surface"


@pytest.mark.slow
def test_depth_and_intrinsics_at_the_network_size(tiny_dataset):
    d = D.load_split(tiny_dataset, "train")
    assert d["rgb"].shape[1:] == (TINY.net_height, TINY.net_width, 3)
    assert d["depth_m"].shape[1:] == (TINY.net_height, TINY.net_width)
    K = d["K"][0]
    # pixel centres at integers: a centred full-size principal point stays centred
    assert K[0, 2] == pytest.approx((TINY.net_width - 1) / 2, abs=1e-9)
    assert K[1, 2] == pytest.approx((TINY.net_height - 1) / 2, abs=1e-9)
    fovy = 2 * np.degrees(np.arctan(TINY.net_height / 2 / K[1, 1]))
    assert fovy == pytest.approx(42.5, abs=1e-9)  # the wrist camera's fovy, whatever the resolution
    assert np.all(np.isfinite(d["depth_m"])) and d["depth_m"].max() < 5.0
    rpy = d["view_rpy_deg"]
    assert np.all(np.abs(rpy) <= 3.0) and np.abs(rpy).max() > 0.1  # upright: small, but jittered
