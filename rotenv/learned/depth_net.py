"""``depth="learned"``: a small U-Net that predicts metric depth from one RGB image (monocular, known K).

Input. The observation's RGB downsampled to the net's size (160x120, ``cv2.INTER_AREA``, as the training
data of :mod:`rotenv.learned.data`), normalised, plus two pixel-coordinate channels (column and row mapped
to [-1, 1]). The coordinates matter: on a tabletop seen from a wrist camera the table's depth is mostly a
function of the image row, and a fully convolutional net cannot otherwise tell where it is in the image.
They are image coordinates, not rays, so that the intrinsics enter in one place only (below).

Known intrinsics: a canonical-focal scheme (Metric3D, Yin et al. 2023). The net predicts the depth the
scene would have if seen with the *training* focal length ``fx_train_px`` (fx at the net's resolution);
the prediction is then multiplied by ``fx_actual / fx_train_px``, where ``fx_actual`` is the observation's
``K[0, 0]`` converted to the net's resolution (times ``net_width / W``). An object of a given image size is
proportionally farther away under a longer focal length, so a camera with another focal length or
resolution still gets metric depth (to the extent the image itself looks like training images; the
vertical focal length is assumed to scale alike, i.e. square pixels). The scale is applied last, after the
upsampling, so doubling ``K``'s focal length doubles every depth exactly.

Output. The net predicts log depth (a learned offset from ``log(depth_init_m)``), so depth is positive by
construction; it is upsampled to the observation's resolution (``cv2.resize``, bilinear) and back-projected
with ``observation.K``: a metric :class:`~rotenv.observation.PointMap`, valid where finite and > 0.

The component sees the :class:`~rotenv.observation.Observation` only (RGB and K): it does not declare
``uses_privileged``, so the pipeline never hands it the true depth. Training: :mod:`rotenv.learned.train_depth`;
the shipped weights (``weights="upright"``) and their model card are in ``rotenv/learned/weights/depth_upright``.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rotenv.errors import RotenvInputError

FAMILY = "depth"
#: RGB normalisation (uint8 -> roughly zero-mean, unit-variance)
RGB_MEAN = 127.5
RGB_STD = 64.0


def _block(c_in: int, c_out: int) -> nn.Sequential:
    """Two 3x3 conv + BatchNorm + ReLU."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class DepthUNet(nn.Module):
    """U-Net: (B, 3, h, w) normalised RGB -> (B, 1, h, w) log depth at the canonical focal length.

    ``base_channels`` c: encoder widths c, 2c, 4c, 8c (and 8c at the bottleneck) over ``levels`` 2x
    poolings; the decoder mirrors it with bilinear upsampling and skip concatenation. ``h`` and ``w`` must be
    divisible by ``2**levels`` (160x120 with 3 levels). The two coordinate channels are added inside.
    """

    def __init__(self, base_channels: int = 16, levels: int = 3, net_width: int = 160, net_height: int = 120,
                 fx_train_px: float = 154.28974404, depth_init_m: float = 0.6) -> None:
        super().__init__()
        if net_width % 2**levels or net_height % 2**levels:
            raise RotenvInputError(f"the net's size {net_width}x{net_height} px must be divisible by 2**levels "
                                   f"= {2**levels}")
        self.arch = dict(base_channels=int(base_channels), levels=int(levels), net_width=int(net_width),
                         net_height=int(net_height), fx_train_px=float(fx_train_px), depth_init_m=float(depth_init_m))
        c = [base_channels * min(2**i, 8) for i in range(levels + 1)]
        self.enc = nn.ModuleList([_block(5, c[0])] + [_block(c[i - 1], c[i]) for i in range(1, levels + 1)])
        self.dec = nn.ModuleList([_block(c[i + 1] + c[i], c[i]) for i in reversed(range(levels))])
        self.head = nn.Conv2d(c[0], 1, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.constant_(self.head.bias, math.log(depth_init_m))
        v, u = torch.meshgrid(torch.linspace(-1, 1, net_height), torch.linspace(-1, 1, net_width), indexing="ij")
        self.register_buffer("coords", torch.stack([u, v])[None], persistent=False)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """``rgb`` (B, 3, h, w) normalised -> (B, 1, h, w) log depth (metres at ``fx_train_px``)."""
        b, _, h, w = rgb.shape
        if (h, w) != tuple(self.coords.shape[2:]):
            raise RotenvInputError(f"DepthUNet takes {self.coords.shape[3]}x{self.coords.shape[2]} px images, got "
                                   f"{w}x{h} (resize with cv2.INTER_AREA first)")
        x = torch.cat([rgb, self.coords.expand(b, -1, -1, -1)], dim=1)
        skips = []
        for i, enc in enumerate(self.enc):
            x = enc(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        for dec, skip in zip(self.dec, reversed(skips[:-1])):
            x = F.interpolate(x, size=skip.shape[2:], mode="bilinear", align_corners=False)
            x = dec(torch.cat([x, skip], dim=1))
        return self.head(x)


def rgb_to_tensor(rgb_net: np.ndarray) -> torch.Tensor:
    """(B, h, w, 3) or (h, w, 3) uint8 -> (B, 3, h, w) float32, normalised."""
    a = np.asarray(rgb_net)
    if a.ndim == 3:
        a = a[None]
    t = torch.from_numpy(np.ascontiguousarray(a)).permute(0, 3, 1, 2).float()
    return (t - RGB_MEAN) / RGB_STD


def build_model(arch: dict[str, Any]) -> DepthUNet:
    """A :class:`DepthUNet` from its constructor arguments (a weights file's ``rotenv_arch``)."""
    try:
        return DepthUNet(**arch)
    except TypeError as err:
        raise RotenvInputError(f"depth weights' architecture {arch} does not fit DepthUNet ({err})") from err


__all__ = ["DepthUNet", "build_model", "rgb_to_tensor"]
