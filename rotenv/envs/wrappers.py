"""Gymnasium wrappers for reinforcement-learning clients (see ``docs/rl.md``).

The env's own observation (640x480 RGB, depth and segmentation) makes a stable-baselines3
``MultiInputPolicy`` of about 148.5M parameters. An agent that searches over camera rotations needs far
less: where the camera is and what the last view did to each object. :class:`CompactObservation` gives
that as one flat float32 vector; Gymnasium's own ``RescaleAction(env, np.float32(-1), np.float32(1))`` gives
the symmetric, normalised action box that stable-baselines3 recommends (no rotenv code is needed for that).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from rotenv.camera import AXES
from rotenv.config import config_from_kwargs
from rotenv.errors import InvalidConfigError
from rotenv.evaluation.pair import OBJECT_METRICS


@dataclass(frozen=True)
class CompactObservationConfig:
    """What :class:`CompactObservation` puts into its vector.

    ``keys``: per-object info metrics, one entry per object slot each (any of
    :data:`rotenv.evaluation.pair.OBJECT_METRICS`). ``fill``: the value of a metric entry whose slot is not valid
    or whose metric is not a finite number. ``deg_scale``: metrics whose name ends in ``_deg`` (angles in
    [0, 180] degrees) are divided by it (180: they lie in [0, 1]); the other metrics (unitless drifts) are
    passed as they are.
    """

    keys: tuple[str, ...] = ("icp_c_deg", "gar_icp_c_deg")
    fill: float = 0.0
    deg_scale: float = 180.0

    def __post_init__(self) -> None:
        keys = (self.keys,) if isinstance(self.keys, str) else tuple(self.keys)
        object.__setattr__(self, "keys", keys)
        if not keys:
            raise InvalidConfigError(f"keys must name at least one per-object metric, got {list(keys)}; "
                                     f"known: {', '.join(OBJECT_METRICS)}")
        unknown = [k for k in keys if k not in OBJECT_METRICS]
        if unknown:
            raise InvalidConfigError(f"keys {unknown} are not per-object metrics; known: {', '.join(OBJECT_METRICS)}")
        if len(set(keys)) != len(keys):
            raise InvalidConfigError(f"keys must not repeat a metric, got {list(keys)}")
        if not np.isfinite(self.fill):
            raise InvalidConfigError(f"fill must be a finite number, got {self.fill}")
        if not (np.isfinite(self.deg_scale) and self.deg_scale > 0):
            raise InvalidConfigError(f"deg_scale must be a finite number > 0, got {self.deg_scale}")

    def scale(self, key: str) -> float:
        return float(self.deg_scale) if key.endswith("_deg") else 1.0

    def bounds(self, key: str) -> tuple[float, float]:
        """The range of ``key``'s entries: an angle in [0, 180] deg scaled, else unbounded; ``fill`` included."""
        lo, hi = (0.0, 180.0 / self.deg_scale) if key.endswith("_deg") else (-np.inf, np.inf)
        return min(lo, self.fill), max(hi, self.fill)


class CompactObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the image observation with a flat float32 vector for rotation-search agents.

    Layout (``entry_names`` names every entry; :meth:`split` cuts a vector into named parts):

    - ``rotation`` (3,): the achieved camera rotation (roll, pitch, yaw) relative to the reference view,
      ``info["camera_rotation_rad"]`` divided by the env's action bounds (``max_rotation_deg``), clipped to
      [-1, 1] (``rotation_mode="robot"`` can overshoot a bound). In the other modes, with Gymnasium's
      ``RescaleAction(env, np.float32(-1), np.float32(1))``, it is the last normalised action.
    - ``measured`` (1,): 1 after a step, 0 at reset (reset computes no metrics).
    - one block per ``keys`` entry (N,), N = ``env.unwrapped.n_slots``: the last step's metric per object
      slot, ``_deg`` metrics divided by ``deg_scale``; ``fill`` where the slot is not valid or the metric
      is not finite.
    - ``valid`` (N,): 1.0 where ``info["valid"]``: after a step, the object counts in the (reference,
      current) pair; at reset, it is valid in the reference view (an object invalid there stays invalid
      for the whole episode). Unused slots are 0.

    At reset the vector is: rotation 0 (the reference view), measured 0, every metric entry ``fill``, and
    the reference view's ``valid``. Reward, termination and ``info`` pass through unchanged (``info`` keeps
    its NaN). Needs ``control="camera"`` (a (3,) rotation action). ``kwargs``:
    :class:`CompactObservationConfig` fields.
    """

    def __init__(self, env: gym.Env, **kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, **kwargs)  # env.spec can rebuild the wrapped env
        gym.Wrapper.__init__(self, env)
        self.config = config_from_kwargs(CompactObservationConfig, kwargs, "CompactObservation")
        base = env.unwrapped
        space = base.action_space
        if not (isinstance(space, gym.spaces.Box) and space.shape == (3,)):
            raise InvalidConfigError(f"CompactObservation needs control='camera' (a (3,) rotation action in radians), "
                                     f"got the action space {space}")
        self._bound_rad = np.asarray(space.high, dtype=np.float64)
        self.n_slots = n = int(base.n_slots)
        keys = self.config.keys
        self.entry_names: tuple[str, ...] = (
            tuple(f"rotation_{a}" for a in AXES) + ("measured",)
            + tuple(f"{k}[{i}]" for k in keys for i in range(n)) + tuple(f"valid[{i}]" for i in range(n)))
        bounds = [self.config.bounds(k) for k in keys for _ in range(n)]
        low = [-1.0] * 3 + [0.0] + [lo for lo, _ in bounds] + [0.0] * n
        high = [1.0] * 3 + [1.0] + [hi for _, hi in bounds] + [1.0] * n
        self.observation_space = gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32),
                                                dtype=np.float32)
        self._warned: set[str] = set()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        _, info = self.env.reset(seed=seed, options=options)
        return self._vector(np.zeros(3), info, measured=False), info

    def step(self, action):
        _, reward, terminated, truncated, info = self.env.step(action)
        return self._vector(info["camera_rotation_rad"], info, measured=True), reward, terminated, truncated, info

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """A compact vector (or a batch, entries on the last axis) as named parts: ``rotation`` (3,),
        ``measured`` (1,), each key (N,), ``valid`` (N,)."""
        obs = np.asarray(obs)
        n, keys = self.n_slots, self.config.keys
        out = {"rotation": obs[..., :3], "measured": obs[..., 3:4]}
        for j, k in enumerate(keys):
            out[k] = obs[..., 4 + j * n: 4 + (j + 1) * n]
        out["valid"] = obs[..., 4 + len(keys) * n:]
        return out

    def _vector(self, rotation_rad, info: dict, measured: bool) -> np.ndarray:
        n, cfg = self.n_slots, self.config
        valid = np.asarray(info["valid"], dtype=bool).reshape(n)
        rot = np.clip(np.asarray(rotation_rad, dtype=np.float64).reshape(3) / self._bound_rad, -1.0, 1.0)
        parts = [rot, [float(measured)]]
        for k in cfg.keys:
            if not measured:
                parts.append(np.full(n, cfg.fill))
                continue
            if k not in info:
                present = [key for key in OBJECT_METRICS if key in info]
                raise InvalidConfigError(f"CompactObservation key {k!r} is not in this env's step info (the MDE "
                                         f"metrics need mde_metrics on); per-object keys here: {', '.join(present)}")
            x = np.asarray(info[k], dtype=np.float64).reshape(n) / cfg.scale(k)
            ok = valid & np.isfinite(x)
            if (valid & ~ok).any() and k not in self._warned:
                self._warned.add(k)
                warnings.warn(f"CompactObservation: {k!r} is not finite for valid objects (e.g. gar_* with gar=False); "
                              f"those entries read fill={cfg.fill}", stacklevel=3)
            parts.append(np.where(ok, x, cfg.fill))
        parts.append(valid.astype(np.float64))
        return np.concatenate(parts).astype(np.float32)
