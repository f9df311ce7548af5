#!/usr/bin/env python
"""Make ``docs/img/third_person_drift.png``: a drifting layout next to the truth, seen from the wrist and from
outside.

``prior_bias`` (alpha 0.5: each predicted rotation follows only half of the camera rotation, so the layout
turns away from the truth by half the angle), ``gar=False``, the default tabletop scene, seed 0, 640x480,
``render_profile="quality"``; the wrist camera rolls by 30 deg. The wrist camera looks down at the table, so
the roll turns the layout about a near-vertical axis: the outside camera looks from high above
(``ThirdPersonCamera(elevation_deg=70)``) to show the turn. Left: ``env.overlay_picture()`` (the layouts drawn
over the wrist view); right: ``env.third_person_picture()`` with this view's layout as red ghosts over the
true objects (grey), drawn by MuJoCo. It prints the mean rotation error and ICP-C over the valid objects (the
README's caption quotes them).

Run: ``python scripts/make_third_person_picture.py`` (``--out FILE``, ``--width``/``--height``,
``--rpy-deg``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import rotenv
from rotenv.io.bop import write_rgb_png
from rotenv.viz.third_person import ThirdPersonCamera

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "third_person_drift.png"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--elevation-deg", type=float, default=70.0, help="the outside camera's elevation")
    p.add_argument("--rpy-deg", default="30,0,0", help="the camera rotation (roll, pitch, yaw), degrees")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    env = gym.make(rotenv.ENV_ID, width=a.width, height=a.height, reconstructor="prior_bias",
                   reconstructor_kwargs={"alpha": 0.5}, gar=False, render_profile="quality").unwrapped
    env.reset(seed=a.seed)
    rpy = [float(x) for x in a.rpy_deg.split(",")]
    _, _, _, _, info = env.step(np.radians(rpy))
    wrist = env.overlay_picture()
    third = env.third_person_picture(a.width, a.height, layers=("recon",),
                                     camera=ThirdPersonCamera(elevation_deg=a.elevation_deg))
    env.close()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_rgb_png(a.out, np.hstack([wrist, third]))
    ok = info["valid"]
    stats = {"valid": int(ok.sum()), "objects": int(len(ok)), "rot_err_deg": float(np.mean(info["rot_err_deg"][ok])),
             "rot_err_range_deg": (float(np.min(info["rot_err_deg"][ok])), float(np.max(info["rot_err_deg"][ok]))),
             "icp_c_deg": float(np.mean(info["icp_c_deg"][ok])), "out": str(a.out)}
    print(f"wrote {a.out}: (roll, pitch, yaw) = ({a.rpy_deg}) deg, {stats['valid']} of {stats['objects']} objects valid, mean "
          f"rotation error {stats['rot_err_deg']:.1f} deg, mean ICP-C {stats['icp_c_deg']:.1f} deg")
    return stats


if __name__ == "__main__":
    main()
