"""``rotation_mode="frames"``: the study's constant-FOV crops of a recorded frame (the protocol of frame folders).

Each episode's reference view is one recorded frame (:class:`~rotenv.io.frames.FrameData`). A camera rotation
``a`` is synthesised as the study's constant-FOV homography crop of that frame
(:func:`rotenv.protocols.crop.warp_view`, arXiv 2606.22987 Eqs. 2-4): the frame's own pinhole intrinsics are
the source, the target crop is the paper's 56.9 deg camera scaled to the image width (or the
:class:`~rotenv.protocols.crop.CropOptions` given as ``rotation_kwargs``). The optical centre does not move,
so ``t_cur_ref = 0``.
"""
from __future__ import annotations

import numpy as np

from rotenv.camera import Intrinsics, action_from_rot, rot_from_action
from rotenv.errors import InvalidConfigError
from rotenv.io.frames import FrameData
from rotenv.protocols.base import CameraMotion
from rotenv.protocols.crop import CropOptions, HomographyConfig, crop_target, warp_view
from rotenv.sim.render import Frame, RenderConfig


class RecordedFrameCrop:
    """``frames``: ``reset(frame)`` takes a :class:`~rotenv.io.frames.FrameData`; ``apply(a)`` returns the pure
    rotation ``R_cur_ref = Rot(a)^T``; ``observe()`` the homography crop of the frame and its valid pixels.
    Options (``rotation_kwargs``): :class:`~rotenv.protocols.crop.CropOptions`."""

    name = "frames"
    summary = "the study's constant-FOV crops of a recorded frame (frame folders)"
    subject = "frame"
    options = CropOptions

    def __init__(self, render: RenderConfig, control: str = "camera", **options) -> None:
        if control != "camera":
            raise InvalidConfigError("rotation_mode='frames' synthesises rotations of one recorded frame; it needs "
                                     f"control='camera', got control={control!r}")
        #: the target crop: the observation's intrinsics
        self.intrinsics: Intrinsics = crop_target(CropOptions(**options), render.width, render.height)
        self.frame: FrameData | None = None
        self.homography_config: HomographyConfig | None = None
        self._R_cur_ref = np.eye(3)

    def source_intrinsics(self, frame: FrameData) -> HomographyConfig:
        """The (frame's camera, target crop) pair; :class:`InvalidConfigError` when the crop does not fit."""
        K = np.asarray(frame.K, dtype=np.float64)
        h, w = frame.depth_m.shape
        src = Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(w), int(h))
        try:
            return HomographyConfig(source=src, target=self.intrinsics)
        except InvalidConfigError as e:
            raise InvalidConfigError(f"frame {frame.frame_id!r}: {e}; choose a narrower target crop with "
                                     "rotation_kwargs={'target_hfov_deg': ...}") from None

    def reset(self, frame: FrameData, arm_qpos=None) -> CameraMotion:
        self.homography_config = self.source_intrinsics(frame)
        self.frame = frame
        self._src = Frame(rgb=frame.rgb, depth_m=frame.depth_m.astype(np.float32, copy=False),
                          instance=frame.instance.astype(np.int32, copy=False))
        self._R_cur_ref = np.eye(3)
        return self._motion(np.eye(3))

    def _motion(self, R_cur_ref: np.ndarray) -> CameraMotion:
        T = self.frame.T_world_cam
        R_wc0 = np.eye(3) if T is None else np.asarray(T[:3, :3])
        p_wc0 = np.zeros(3) if T is None else np.asarray(T[:3, 3])
        return CameraMotion(R_wc0 @ R_cur_ref.T, p_wc0.copy(), R_cur_ref, np.zeros(3),
                            rotation_rad=action_from_rot(R_cur_ref.T).astype(np.float64), translation_m=np.zeros(3))

    def apply(self, action: np.ndarray) -> CameraMotion:
        self._R_cur_ref = rot_from_action(action).T
        return self._motion(self._R_cur_ref)

    def observe(self) -> tuple[Frame, np.ndarray]:
        t = self.intrinsics
        return warp_view(self._src, self.homography_config.source, t, self._R_cur_ref, (t.width, t.height))

    def close(self) -> None:
        self.frame = None


__all__ = ["RecordedFrameCrop"]
