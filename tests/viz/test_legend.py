"""rotenv.viz.legend and the legend of ``render()``'s 2D overlay: every colour the frame draws is named, in
its exact colour, and no other."""
from __future__ import annotations

import numpy as np

from helpers import axis_action, make_env
from rotenv.envs import overlay
from rotenv.viz import layers as L
from rotenv.viz.legend import draw_legend


def _swatch_count(img, rgb) -> int:
    return int((img == np.array(rgb, np.uint8)).all(axis=2).sum())


def test_legend_draws_a_swatch_per_entry_in_its_corner():
    img = np.full((120, 160, 3), 7, np.uint8)
    entries = [("a", (1, 200, 3)), ("bb", (250, 4, 5))]
    out = draw_legend(img.copy(), entries, corner="bottom-left")
    changed = (out != 7).any(axis=2)
    ys, xs = np.nonzero(changed)
    assert xs.min() == 0 and ys.max() == 119 and ys.min() > 60 and xs.max() < 100
    for _, rgb in entries:
        assert _swatch_count(out, rgb) >= 9
    assert np.array_equal(draw_legend(img.copy(), []), img)


def test_render_frame_legend_names_the_drawn_layouts():
    env = make_env(width=160, height=120, num_objects=2, reconstructor="prior_bias",
                   reconstructor_kwargs={"alpha": 0.5}, gar=True, render_mode="rgb_array")
    env.reset(seed=0)
    at_reset = env.render()
    entries0 = overlay.legend_entries(env.evaluator.view, None, env.evaluator.visible)
    assert [t for t, _ in entries0] == [L.CURRENT.label, L.GAR.label]  # no reference layout carried yet
    env.step(axis_action("roll", 20.0))
    frame = env.render()
    entries = overlay.legend_entries(env.last_view, env.evaluator.view, env._last_pair["valid"])
    assert [t for t, _ in entries][:3] == [L.REFERENCE.label, L.CURRENT.label, L.GAR.label]
    bottom_left = frame[60:, :80]
    for _, rgb in entries:
        assert _swatch_count(bottom_left, rgb) >= 9, rgb
    assert _swatch_count(at_reset[60:, :80], L.REFERENCE.rgb) == 0
    env.close()
