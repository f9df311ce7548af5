"""rotenv.config.config_from_kwargs: a settings object's values are checked against the dataclass's
annotations, and every refusal names the key, the type expected, the value given and the allowed keys.

Expected messages are written out here, not taken from the code under test."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rotenv.config import config_from_kwargs
from rotenv.errors import InvalidConfigError


@dataclasses.dataclass(frozen=True)
class _Cfg:
    """String annotations (this module has ``from __future__ import annotations``), as the configs have."""

    rate: float = 0.5
    count: int = 3
    flag: bool = True
    label: str = "a"
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    passes: tuple[int, ...] = (4,)
    names: tuple[str, ...] = ("x", "y")
    limit: int | None = None
    pair: tuple = (1.0, 2.0)
    name: str = "cfg"


GOOD = [dict(rate=1), dict(rate=0.25), dict(rate=np.float32(0.5)), dict(count=7), dict(count=np.int64(2)),
        dict(flag=False), dict(label="b"), dict(up=[0, 1, 0]), dict(up=(0.0, 0.5, 0.5)), dict(passes=[]),
        dict(passes=[1, 2, 3]), dict(names="x"), dict(names=["a"]), dict(limit=None), dict(limit=5),
        dict(pair=[3.0, 4.0])]
BAD = [(dict(rate="x"), "rate: expected a number (float), got 'x' (str)"),
       (dict(rate=True), "rate: expected a number (float), got True (bool)"),
       (dict(rate=None), "rate: expected a number (float), got None"),
       (dict(count=2.0), "count: expected an integer (int), got 2.0 (float)"),
       (dict(count="3"), "count: expected an integer (int), got '3' (str)"),
       (dict(count=True), "count: expected an integer (int), got True (bool)"),
       (dict(flag=1), "flag: expected true or false (bool), got 1 (int)"),
       (dict(flag="yes"), "flag: expected true or false (bool), got 'yes' (str)"),
       (dict(label=3), "label: expected a string (str), got 3 (int)"),
       (dict(up=[0, 1]), "up: expected a list of 3 numbers (float), got [0, 1] (list)"),
       (dict(up=[0, 1, 0, 0]), "up: expected a list of 3 numbers (float)"),
       (dict(up="up"), "up: expected a list of 3 numbers (float), got 'up' (str)"),
       (dict(up=[0, "a", 1]), "up: expected a list of 3 numbers (float)"),
       (dict(passes=[1, 2.5]), "passes: expected a list of integers (int)"),
       (dict(passes=4), "passes: expected a list of integers (int), got 4 (int)"),
       (dict(names=[1]), "names: expected a list of strings (str)"),
       (dict(limit=2.5), "limit: expected an integer (int) or None, got 2.5 (float)"),
       (dict(pair=[1.0]), "pair: expected a list of 2 numbers (float), got [1.0] (list)"),
       (dict(pair=[1.0, "b"]), "pair: expected a list of 2 numbers (float)")]


@pytest.mark.parametrize("kw", GOOD, ids=[str(k) for k in GOOD])
def test_config_from_kwargs_accepts_values_of_the_annotated_type(kw):
    cfg = config_from_kwargs(_Cfg, kw, "cfg_kwargs", exclude=("name",))
    for k, v in kw.items():
        assert getattr(cfg, k) is v or getattr(cfg, k) == v


@pytest.mark.parametrize("kw, message", BAD, ids=[str(k) for k, _ in BAD])
def test_config_from_kwargs_names_the_key_the_type_and_the_allowed_keys(kw, message):
    with pytest.raises(InvalidConfigError) as e:
        config_from_kwargs(_Cfg, kw, "cfg_kwargs", exclude=("name",))
    text = str(e.value)
    assert text.startswith("cfg_kwargs: ") and message in text, text
    # the allowed keys, each with its type and default; the excluded field is not one
    for key in ("rate (float, default 0.5)", "count (int, default 3)", "limit (int | None, default None)",
                "up (tuple[float, float, float], default (0.0, 0.0, 1.0))"):
        assert key in text, (key, text)
    assert "name (" not in text


def test_config_from_kwargs_leaves_ranges_to_the_dataclass():
    """A value of the right type but out of range: the dataclass's own message."""
    from rotenv.recon.reference import PriorBias

    with pytest.raises(InvalidConfigError, match=r"alpha must be in \[0, 1\], got 1.5"):
        config_from_kwargs(PriorBias, {"alpha": 1.5}, "reconstructor_kwargs", exclude=("name",))
    with pytest.raises(InvalidConfigError, match=r"expected an object of settings.*got \[1\] \(list\)"):
        config_from_kwargs(PriorBias, [1], "reconstructor_kwargs", exclude=("name",))


def test_every_shipped_config_accepts_its_own_defaults():
    """The type check must not refuse a config's own default values (e.g. a tuple of strings, int | None)."""
    from rotenv.depth.sensor import SensorNoiseConfig
    from rotenv.pipeline.gar import GARConfig
    from rotenv.recon.geometric import Geometric
    from rotenv.pose.icp import IcpPoseConfig
    from rotenv.recon.reference import PriorBias
    from rotenv.protocols.arm import RobotMotionConfig

    for cls in (SensorNoiseConfig, GARConfig, Geometric, IcpPoseConfig, PriorBias, RobotMotionConfig):
        defaults = {f.name: f.default for f in dataclasses.fields(cls)
                    if f.default is not dataclasses.MISSING and f.name != "name"}
        assert config_from_kwargs(cls, defaults, "kwargs", exclude=("name",)) == cls(**defaults), cls
