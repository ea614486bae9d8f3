"""Ego-motion from one blurred frame through its motion field: a VGG16 trunk and a light decoder predict the blur's
field and the depth at 1/4 resolution, and a least-squares solve of the motion-field equations gives the six
camera-frame velocities (vx, vy, vz in m/s; wx, wy, wz in rad/s), differentiably.

The field is the image displacement over the exposure (data_tools.motion_labels): for a static point at normalised
image coordinates (x, y) and depth Z, field / (f T) = A(x, y, Z) [v; w] with, per pixel, the rows
  [-1/Z, 0, x/Z, x y, -(1 + x^2), y] and [0, -1/Z, y/Z, 1 + y^2, -x y, -x]
(data_tools.camera.Camera.motion_field_px_per_s). Through a global shutter a blur streak has no direction: the
field's sign is unobservable, so its loss is sign-invariant and the velocity is scored up to one global sign.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig
from .model import VelocityVGG

OUTPUT_STRIDE = 4  # the decoder's output is 1/4 of the input resolution
RIDGE = 1e-6  # keeps the normal equations solvable when the field is flat (a sky-only frame)


class MotionFieldNet(nn.Module):
    """forward(x (N, 3, H, W) in [0, 1]) -> field (N, 2, H/4, W/4) in input px, log depth (N, 1, H/4, W/4) in log m."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = VelocityVGG(cfg, n_outputs=1)  # its conv blocks: the study's trunk at the configured width
        chans = [m.out_channels for m in self.backbone.vgg.features if isinstance(m, nn.Conv2d)]
        c2, c3, c4 = chans[3], chans[6], chans[9]  # blocks 2 (1/4), 3 (1/8), 4 (1/16)
        mid = max(16, c2)
        self.lateral = nn.ModuleList([nn.Conv2d(c, mid, 1) for c in (c2, c3, c4)])
        self.decode = nn.Sequential(nn.Conv2d(mid, mid, 3, padding=1), nn.ReLU(), nn.Conv2d(mid, 3, 3, padding=1))
        # Blocks 1-4 only: block 5 and the regression head are not used (the solve replaces them).
        pools = [i for i, m in enumerate(self.backbone.vgg.features) if isinstance(m, nn.MaxPool2d)]
        self.backbone.vgg.features = self.backbone.vgg.features[:pools[3] + 1]
        del self.backbone.vgg.classifier

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Field (N, 2, h, w) px over the exposure at the input's scale and log depth (N, 1, h, w), h = H / 4."""
        b2, b3, b4 = self.backbone.block_outputs(x)[1:4]
        size = b2.shape[-2:]
        h = sum(F.interpolate(lat(b), size=size, mode="bilinear", align_corners=False) if b.shape[-2:] != size
                else lat(b) for lat, b in zip(self.lateral, (b2, b3, b4)))
        out = self.decode(F.relu(h))
        return out[:, :2], out[:, 2:]


def grid_coords(h: int, w: int, width_px: int, height_px: int, focal_px: float,
                device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image coordinates (x, y) (h, w) of the centres of an h x w grid over a width_px x height_px image."""
    u = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) * (width_px / w)
    v = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) * (height_px / h)
    y, x = torch.meshgrid((v - height_px / 2) / focal_px, (u - width_px / 2) / focal_px, indexing="ij")
    return x, y


def solve_ego_motion(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                     width_px: int, height_px: int, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Least-squares (v, w) (N, 6) from a field (N, 2, h, w) in px over the exposure and depth (N, 1, h, w) in m.

    exposure_s (N,) s; weight (N, 1, h, w) >= 0 per pixel (0 leaves a pixel out: the sky's depth is unknown).
    Solved by the normal equations with a small ridge, so gradients flow to field and depth.
    """
    n, _, h, w = field_px.shape
    x, y = grid_coords(h, w, width_px, height_px, focal_px, field_px.device)
    x, y = x.expand(n, h, w), y.expand(n, h, w)
    inv = 1.0 / depth_m[:, 0].clamp_min(1e-3)
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    rows_x = torch.stack([-inv, zero, x * inv, x * y, -(one + x * x), y], dim=-1)
    rows_y = torch.stack([zero, -inv, y * inv, one + y * y, -x * y, -x], dim=-1)
    A = torch.stack([rows_x, rows_y], dim=1).reshape(n, -1, 6)  # (N, 2hw, 6)
    b = (field_px / (focal_px * exposure_s.reshape(n, 1, 1, 1))).reshape(n, -1)
    wts = torch.ones_like(b) if weight is None else weight.expand(n, 2, h, w).reshape(n, -1)
    AtA = torch.einsum("npi,np,npj->nij", A, wts, A) + RIDGE * torch.eye(6, device=A.device)
    Atb = torch.einsum("npi,np,np->ni", A, wts, b)
    return torch.linalg.solve(AtA, Atb)


def sign_invariant_field_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over frames of the lesser of the L1 losses of pred and of -pred against target (N, 2, h, w)."""
    m = torch.ones_like(target[:, :1]) if mask is None else mask
    denom = m.sum(dim=(1, 2, 3)).clamp_min(1.0) * 2
    plus = ((pred - target).abs() * m).sum(dim=(1, 2, 3)) / denom
    minus = ((pred + target).abs() * m).sum(dim=(1, 2, 3)) / denom
    return torch.minimum(plus, minus).mean()


def align_sign(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """pred (N, 6) or its negative, per frame, whichever is nearer target (N, 6): the scoring up to one global sign."""
    flip = (pred + target).pow(2).sum(dim=1) < (pred - target).pow(2).sum(dim=1)
    return torch.where(flip[:, None], -pred, pred)
