"""``rotenv frames ...`` and ``rotenv sweep --frames DIR``: the command-line side of frame folders (this module
only calls library functions and agents)."""
from __future__ import annotations

import argparse

from rotenv.cli.args import HelpFormatter as formatter_class
from rotenv.cli.args import json_dict, positive_float, positive_int, seed_list
from rotenv.errors import InvalidConfigError

#: pipeline flags that are not settings of the frame env (they describe a simulated scene)
_SIM_ONLY = ("scene", "num_objects", "render_profile")


def add_frames_parser(sub) -> None:
    """The ``frames`` command with its ``write-sim`` and ``import`` subcommands."""
    f = sub.add_parser("frames", help="frame folders: write rotenv's renders as one, import ADT / RealSense / BOP "
                       "recordings or a plain RGB-D folder, make instance masks", formatter_class=formatter_class)
    fs = f.add_subparsers(dest="frames_command", required=True)
    w = fs.add_parser("write-sim", help="the env's homography reference views of seeded scenes as a frame folder",
                      formatter_class=formatter_class)
    w.add_argument("dir", help="new frame folder")
    w.add_argument("--seeds", type=seed_list, default="0,1", help="comma-separated scene seeds")
    w.add_argument("--scene", default="tabletop", help="scene name in scenes/ or a path")
    w.add_argument("--num-objects", type=positive_int, default=None, help="fixed object count")
    w.add_argument("--width", type=positive_int, default=640, help="target crop width the source view is sized for")
    w.add_argument("--height", type=positive_int, default=480, help="target crop height")
    w.add_argument("--depth-format", default="npy", choices=["npy", "png"], help="float32 metres or 16-bit mm")
    w.set_defaults(func=cmd_frames_write_sim)
    i = fs.add_parser("import", help="convert a recording (ADT sequence folder, RealSense .bag/.db3, BOP scene "
                      "folder, a plain folder of colour + depth PNGs with an intrinsics file) into a frame folder",
                      formatter_class=formatter_class)
    i.add_argument("source", help="ADT sequence folder, RealSense recording (.bag / .db3), BOP scene folder or plain "
                   "RGB-D folder (colour + depth/ + an intrinsics file)")
    i.add_argument("dir", help="new frame folder")
    i.add_argument("--kind", default=None, help="source kind (default: detected): adt, realsense, bop, folder")
    i.add_argument("--masks", default=None, help="RealSense: folder of 16-bit instance PNGs, one per colour frame "
                   "(<frame number>.png or in frame order), in the recorded pixels; without it, make them with "
                   "`rotenv frames masks DIR` after the import")
    i.add_argument("--stride", type=positive_int, default=1, help="keep every n-th frame")
    i.add_argument("--max-frames", type=positive_int, default=None, help="stop after this many frames")
    i.add_argument("--align-to", default=None, choices=["color", "depth"],
                   help="RealSense: resample depth onto the colour camera (color, default) or colour onto depth")
    i.add_argument("--depth-unit-m", type=positive_float, default=None,
                   help="folder: metres per 16-bit depth count (TUM 0.0002, D405 0.0001; default: the intrinsics "
                   "file's, else 0.001, assumed and checked)")
    i.add_argument("--intrinsics", default=None, help="folder: the intrinsics file (JSON, 3x3 K or TUM 'fx fy cx cy "
                   "[k1 k2 p1 p2 k3]'; default: found in the folder)")
    i.set_defaults(func=cmd_frames_import)
    m = fs.add_parser("masks", help="instance masks (and objects) for the frames of a frame folder that have none, "
                      "from their depth: what stands on the supporting plane", formatter_class=formatter_class)
    m.add_argument("dir", help="frame folder (edited in place; overlays in DIR/mask_review/, edits in "
                   "DIR/mask_edits.json)")
    m.add_argument("--overwrite", action="store_true", help="also redo frames that have objects")
    m.add_argument("--segmenter", default="geometric", help="segmenter (rotenv list --family segmenter): "
                   "geometric (from the depth alone), hf_mask (a transformers Mask2Former / MaskFormer), or a plugin's")
    m.add_argument("--segmenter-kwargs", "--mask-kwargs", dest="segmenter_kwargs", type=json_dict, default={},
                   help="JSON options of the segmenter, e.g. geometric '{\"band_max_m\": 0.25}', hf_mask "
                   "'{\"model\": \"facebook/mask2former-swin-tiny-coco-instance\"}'")
    m.set_defaults(func=cmd_frames_masks)


def cmd_frames_write_sim(a: argparse.Namespace) -> int:
    from rotenv.agents.sim_frames import write_sim_frames

    path = write_sim_frames(a.dir, a.seeds, scene=a.scene, num_objects=a.num_objects, width=a.width,
                            height=a.height, depth_format=a.depth_format)
    print(f"rotenv frames write-sim: wrote {len(a.seeds)} frame(s) to {path}")
    return 0


def cmd_frames_import(a: argparse.Namespace) -> int:
    from rotenv.io.frame_import import import_frames
    from rotenv.io.frames import read_frame_folder

    options = {k: v for k, v in (("align_to", a.align_to), ("depth_unit_m", a.depth_unit_m),
                                 ("intrinsics", a.intrinsics)) if v is not None}
    path, kind, n = import_frames(a.source, a.dir, kind=a.kind, masks=a.masks, stride=a.stride,
                                  max_frames=a.max_frames, options=options)
    print(f"rotenv frames import: {kind} source {a.source} -> {n} frame(s) in {path}")
    folder = read_frame_folder(path.parent)
    src = folder.source
    said = []
    if "depth_unit_from" in src:
        said.append(f"depth unit {src['depth_unit_m']:g} m per count ({src['depth_unit_from']})")
    if "undistorted" in src:
        said.append(f"lens distortion ({src.get('distortion_model', 'OpenCV')}) undone" if src["undistorted"]
                    else "no lens distortion")
    if folder.max_objects == 0:  # what `frames masks` is for: frames that have none
        said.append(f"no masks yet: rotenv frames masks {a.dir}")
    if said:
        print("  " + "; ".join(said))
    return 0


def cmd_frames_masks(a: argparse.Namespace) -> int:
    from rotenv.segment.frame_masks import REVIEW_DIR, make_frame_masks

    done = make_frame_masks(a.dir, a.segmenter, a.segmenter_kwargs, overwrite=a.overwrite)
    if not done:
        print(f"rotenv frames masks: every frame of {a.dir} has objects already (--overwrite to redo them)")
        return 0
    for fid, k in done:
        print(f"  {fid}: {k} mask(s)")
    print(f"rotenv frames masks: {len(done)} frame(s) of {a.dir}; review them in {a.dir}/{REVIEW_DIR}/")
    return 0


def frames_sweep_config(a: argparse.Namespace, env_kw: dict, seeds, given: set):
    """The :class:`~rotenv.agents.sweep.SweepConfig` of ``rotenv sweep --frames DIR`` (no ``--config``)."""
    from rotenv.agents.sweep import SweepConfig

    if a.config:
        raise InvalidConfigError("--frames and --config: put frames = \"DIR\" in the config file instead")
    kw = {k: v for k, v in env_kw.items() if k not in _SIM_ONLY}
    run_kw = {"workers": a.workers, "executor": a.executor or "auto"}
    if a.ray_address:
        run_kw["ray_address"] = a.ray_address
    # default: every frame; --episodes / --seed pick frames seed .. seed + episodes - 1
    extra = ({"seeds": seeds} if seeds else
             {"episodes": a.episodes if "episodes" in given else None, "seed": a.seed})
    return SweepConfig(axes=a.axes, step_deg=a.step_deg, env_kwargs=kw, frames=a.frames, **extra, **run_kw)


__all__ = ["add_frames_parser", "cmd_frames_import", "cmd_frames_masks", "cmd_frames_write_sim", "frames_sweep_config"]
