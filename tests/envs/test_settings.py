"""rotenv.envs.settings: env settings are type-checked with one-line errors (issue 21, item 6): a string for a
bool, a fraction or a string for a pixel count, a JSON string for a kwargs dict are refused naming the
setting, not coerced (``gar="no"`` used to run GAR, ``width=641.5`` a 641-wide image)."""
from __future__ import annotations

import gymnasium as gym
import pytest

import rotenv
from rotenv.envs.settings import split_settings
from rotenv.errors import InvalidConfigError

BAD = [
    ({"gar": "no"}, r"gar: expected true or false \(bool\), got 'no' \(str\)"),
    ({"width": 641.5}, r"width: expected an integer \(int\), got 641.5 \(float\)"),
    ({"width": "640"}, r"width: expected an integer \(int\), got '640' \(str\)"),
    ({"reconstructor": "prior_bias", "reconstructor_kwargs": '{"alpha": 0.5}'},
     r"reconstructor_kwargs: expected an object \(dict\), got '\{\"alpha\": 0.5\}' \(str\)"),
    ({"min_visible_pixels": True}, r"min_visible_pixels: expected an integer"),
]


@pytest.mark.parametrize("kw, needle", BAD)
def test_a_setting_of_the_wrong_type_is_one_line_naming_it(kw, needle):
    with pytest.raises(InvalidConfigError, match=needle) as e:
        split_settings(kw)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("env_id, extra", [(rotenv.ENV_ID, {})])
def test_the_env_factories_refuse_them(env_id, extra):
    for kw, needle in BAD[:4]:
        with pytest.raises(InvalidConfigError, match=needle):
            gym.make(env_id, **extra, **kw)


def test_settings_of_the_right_type_pass_unchanged():
    pipe, env = split_settings({"gar": False, "width": 320, "height": 240, "reconstructor": "prior_bias",
                                "reconstructor_kwargs": {"alpha": 0.5}})
    assert pipe.gar is False and (env.width, env.height) == (320, 240) and pipe.reconstructor_kwargs == {"alpha": 0.5}
