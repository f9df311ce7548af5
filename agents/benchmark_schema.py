"""The ``card.json`` schema ``rotenv-card/1`` (documented in ``docs/benchmark.md``) and its check.

:data:`SCHEMA` lists every required key with its type; an interval (``"interval"``) is an
:class:`rotenv.reporting.intervals.Interval` as a dict (``estimate``, ``low``, ``high``: numbers or null;
``n_scenes``; ``confidence``; ``statistic``). :func:`validate_card` names the first key that is missing or of
the wrong type, so a card from another version or a hand-edited one is refused in one line.
"""
from __future__ import annotations

from rotenv.agents.benchmark_card import CARD_SCHEMA, PER_SCENE_KEYS
from rotenv.errors import InvalidConfigError

NUM = (int, float)
OPT_NUM = (int, float, type(None))
INTERVAL_KEYS = {"estimate": OPT_NUM, "low": OPT_NUM, "high": OPT_NUM, "n_scenes": int, "confidence": float,
                 "statistic": str}

#: required keys, their types (a dict: a nested object; "interval": an interval; a list [x]: a list of x)
SCHEMA: dict = {
    "schema": str,
    "label": str,
    "protocol": {"name": str, "protocol": str, "variant": str, "fingerprint": str, "seeds": [int],
                 "step_deg": NUM, "max_rotation_deg": [NUM], "width": int, "height": int, "rotation_mode": str,
                 "render_profile": str, "scene": str, "views_per_scene": int},
    "pipeline": {"reconstructor": str, "depth": str, "gar": bool},
    "headline": {"icp_c_deg": "interval", "gar_icp_c_deg": "interval", "gar_gain_pct": "interval"},
    "per_axis": dict,
    "corners": [{"view": str, "icp_c_deg": "interval", "gar_icp_c_deg": "interval"}],
    "metrics": {k: "interval" for k in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "gar_rot_err_deg", "trans_drift",
                                        "gar_trans_drift", "scale_drift", "gar_scale_drift", "tilt_err_deg",
                                        "gar_tilt_err_deg", "rot_can_deg", "pen_rate_delta", "gar_pen_rate_delta")},
    "per_symmetry": dict,
    "accuracy": {w: {f"{p}{k}": "interval" for p in ("", "gar_") for k in ("ar_mssd", "ar_mspd", "ar")}
                 for w in ("reference", "rotated")},
    "failures": {"object_views": int, "valid": int, "by_reason": dict},
    "time": {"step_ms_median": OPT_NUM, "step_ms_mean": OPT_NUM, "step_s_total": OPT_NUM, "views": int},
    "per_scene": {"scene_key": [str], "scenes": [list], "values": {k: [OPT_NUM] for k in PER_SCENE_KEYS}},
    "worst_case": {"metric": str, "roll_deg": NUM, "pitch_deg": NUM, "yaw_deg": NUM, "value": NUM, "budget": int},
    "provenance": {"rotenv_version": str, "components": dict, "weights": dict, "served": dict, "machine": dict,
                   "date_utc": str},
}


def _type_name(t) -> str:
    ts = t if isinstance(t, tuple) else (t,)
    return " or ".join("null" if x is type(None) else x.__name__ for x in ts)


def _check(value, spec, where: str) -> None:
    if spec == "interval":
        _check(value, INTERVAL_KEYS, where)
        return
    if isinstance(spec, dict):
        if not isinstance(value, dict):
            raise InvalidConfigError(f"{where}: expected an object, got {type(value).__name__}")
        for k, sub in spec.items():
            if k not in value:
                raise InvalidConfigError(f"{where}: missing key {k!r}")
            _check(value[k], sub, f"{where}.{k}")
        return
    if isinstance(spec, list):
        if not isinstance(value, list):
            raise InvalidConfigError(f"{where}: expected a list, got {type(value).__name__}")
        for i, x in enumerate(value):
            _check(x, spec[0], f"{where}[{i}]")
        return
    ok = isinstance(value, spec) and not (isinstance(value, bool) and bool not in (spec if isinstance(spec, tuple)
                                                                                    else (spec,)))
    if not ok:
        raise InvalidConfigError(f"{where}: expected {_type_name(spec)}, got {type(value).__name__} {value!r:.60}")


def validate_card(card, source: str = "card") -> None:
    """Raise :class:`~rotenv.errors.InvalidConfigError` naming the first key of ``card`` that is missing or of the
    wrong type, or a schema version other than :data:`CARD_SCHEMA`; the per-scene lists must match the scenes."""
    if not isinstance(card, dict):
        raise InvalidConfigError(f"{source}: expected a score card (a JSON object), got {type(card).__name__}")
    if card.get("schema") != CARD_SCHEMA:
        raise InvalidConfigError(f"{source}: schema {card.get('schema')!r}; this rotenv reads {CARD_SCHEMA!r} cards")
    _check(card, SCHEMA, source)
    n = len(card["per_scene"]["scenes"])
    for k, v in card["per_scene"]["values"].items():
        if len(v) != n:
            raise InvalidConfigError(f"{source}: per_scene.values.{k} has {len(v)} values for {n} scenes")


__all__ = ["SCHEMA", "validate_card"]
