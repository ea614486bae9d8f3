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
from .errors import VelnetError
from .model import VelocityVGG, build_model

OUTPUT_STRIDE = 4  # the decoder's output is 1/4 of the input resolution
RIDGE = 1e-6  # keeps the normal equations solvable when the field is flat (a sky-only frame)
# A rolling shutter's rows see the motion of their own times: (v, w) varies over a readout (hand-held shake of up to
# 4 Hz turns by up to a radian of phase over 90 ms), so the solve takes it as a polynomial in the row time.
ROW_TIME_DEGREE = 3  # the oracle's error falls to degree 3, little beyond (train and val of a 64 px hand-held set)


class MotionFieldNet(VelocityVGG):
    """forward(x (N, 3, H, W) in [0, 1], exposure_s (N,) s) -> (N, 6) normalised ego-velocities (the study's targets).

    The study's VGG16 blocks 1-4 at the configured width; a light decoder on blocks 2-4 (1/4, 1/8, 1/16) to the
    field (2, px over the exposure at the input's scale) and log depth (1, log m) at 1/4 resolution (`dense`);
    the solve of the motion-field equations with the camera's focal length and readout (set from the training data)
    and the frame's exposure. `trunk` is the dense output, `head` the solve: what calibration caches and reuses.
    """

    def __init__(self, cfg: ModelConfig, n_outputs: int = 6):
        super().__init__(cfg, n_outputs)
        # Blocks 1-4 only: block 5 and the regression head are not used (the solve replaces them).
        pools = [i for i, m in enumerate(self.vgg.features) if isinstance(m, nn.MaxPool2d)]
        self.vgg.features = self.vgg.features[:pools[3] + 1]
        del self.vgg.classifier
        chans = [m.out_channels for m in self.vgg.features if isinstance(m, nn.Conv2d)]
        c2, c3, c4 = chans[3], chans[6], chans[9]
        mid = max(16, c2)
        self.lateral = nn.ModuleList([nn.Conv2d(c, mid, 1) for c in (c2, c3, c4)])
        self.decode = nn.Sequential(nn.Conv2d(mid, mid, 3, padding=1), nn.ReLU(), nn.Conv2d(mid, 3, 3, padding=1))
        # The camera the solve assumes (focal length and image size in px of the network's input): train sets it
        # from the dataset, the checkpoint keeps it.
        self.register_buffer("focal_px", torch.tensor(38.0))
        self.register_buffer("input_wh", torch.tensor([64.0, 64.0]))
        self.register_buffer("readout_s", torch.tensor(0.0))  # a rolling shutter's (0: global), from the data too

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        """A checkpoint from before the solve knew the row timing solves as it was trained: a global shutter's."""
        state_dict.setdefault(prefix + "readout_s", torch.tensor(0.0))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @property
    def fc7_dim(self) -> int:
        """No fc7: the features a motion-field model has are its conv blocks."""
        raise VelnetError("a motion_field model has no fc7 layer; read its conv blocks (conv3, conv4)")

    def fc7(self, x, pre_relu=False, exposure_s=None):
        """No fc7 (see fc7_dim)."""
        return self.fc7_dim

    def dense(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Field (N, 2, h, w) px over the exposure at the input's scale and log depth (N, 1, h, w), h = H / 4."""
        b2, b3, b4 = self.block_outputs(x)[1:4]
        size = b2.shape[-2:]
        h = sum(F.interpolate(lat(b), size=size, mode="bilinear", align_corners=False) if b.shape[-2:] != size
                else lat(b) for lat, b in zip(self.lateral, (b2, b3, b4)))
        out = self.decode(F.relu(h))
        return out[:, :2], out[:, 2:]

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The dense prediction (N, 3, h, w): field and log depth."""
        return torch.cat(self.dense(x), dim=1)

    def solve(self, dense: torch.Tensor, exposure_s: torch.Tensor) -> torch.Tensor:
        """(N, 6) ego-velocity in target units (m/s, deg/s) from a dense prediction (N, 3, h, w) and exposures (N,) s."""
        w, h = (int(v) for v in self.input_wh.tolist())
        return ego_from_dense(dense[:, :2].float(), dense[:, 2:3].float(), exposure_s.float(), float(self.focal_px),
                              w, h, readout_s=float(self.readout_s))

    def head(self, features: torch.Tensor, exposure_s: torch.Tensor | None = None) -> torch.Tensor:
        """The solve on a dense prediction, normalised as the targets are: (N, 6)."""
        if exposure_s is None:
            raise VelnetError("a motion_field model needs each frame's exposure time (exposure_s)")
        e = torch.as_tensor(exposure_s, dtype=torch.float32, device=features.device).reshape(-1)
        return (self.solve(features, e) - self.target_mean) / self.target_std

    def forward(self, x: torch.Tensor, exposure_s: torch.Tensor | None = None) -> torch.Tensor:
        """(N, 3, H, W) in [0, 1] and exposure_s (N,) s -> (N, 6) normalised ego-velocities; without exposure_s the
        dense prediction (N, 3, h, w) (what training's losses read, through DDP's forward)."""
        return self.trunk(x) if exposure_s is None else self.head(self.trunk(x), exposure_s)


def build_network(cfg: ModelConfig, n_outputs: int = 1) -> VelocityVGG:
    """The network a ModelConfig names: the study's regressor (velnet.model.build_model) or the motion-field one."""
    if cfg.head == "motion_field":
        return MotionFieldNet(cfg, n_outputs)
    return build_model(cfg, n_outputs)


def grid_coords(h: int, w: int, width_px: int, height_px: int, focal_px: float,
                device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image coordinates (x, y) (h, w) of the centres of an h x w grid over a width_px x height_px image."""
    u = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) * (width_px / w)
    v = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) * (height_px / h)
    y, x = torch.meshgrid((v - height_px / 2) / focal_px, (u - width_px / 2) / focal_px, indexing="ij")
    return x, y


def solve_ego_motion(field_px: torch.Tensor, depth_m: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                     width_px: int, height_px: int, weight: torch.Tensor | None = None,
                     readout_s: float = 0.0) -> torch.Tensor:
    """Least-squares (v, w) (N, 6) at the frame time from a field (N, 2, h, w) in px over the exposure and depth
    (N, 1, h, w) in m.

    exposure_s (N,) s; weight (N, 1, h, w) >= 0 per pixel (0 leaves a pixel out: the sky's depth is unknown).
    readout_s > 0 (a rolling shutter): grid row r was exposed about its own time t_r (data_tools.exposure.row_times_s)
    and shows the motion of then, so (v, w) is solved as a polynomial of degree ROW_TIME_DEGREE in t_r and its value
    at t = 0 (the frame time, the labels' time) returned. Solved by the normal equations with a small ridge, so
    gradients flow to field and depth.
    """
    n, _, h, w = field_px.shape
    x, y = grid_coords(h, w, width_px, height_px, focal_px, field_px.device)
    x, y = x.expand(n, h, w), y.expand(n, h, w)
    b = field_px / (focal_px * exposure_s.reshape(n, 1, 1, 1))  # (N, 2, h, w) the image velocity, rad/s
    if readout_s > 0:
        # Row r shows the point seen at the frame time (the pixel's) where it was at t_r: the field equations hold
        # there, t_r times the image velocity away (1-2 px of hand-held shake over a 90 ms readout).
        t_r = ((torch.arange(h, device=x.device, dtype=x.dtype) + 0.5) / h - 0.5).view(1, h, 1) * readout_s
        x, y = x + b[:, 0] * t_r, y + b[:, 1] * t_r
    inv = 1.0 / depth_m[:, 0].clamp_min(1e-3)
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    rows_x = torch.stack([-inv, zero, x * inv, x * y, -(one + x * x), y], dim=-1)
    rows_y = torch.stack([zero, -inv, y * inv, one + y * y, -x * y, -x], dim=-1)
    A = torch.stack([rows_x, rows_y], dim=1)  # (N, 2, h, w, 6)
    if readout_s > 0:
        # Row times in readouts (-0.5..0.5) keep the columns of one scale; the grid row's time is its rows' mean.
        tau = (torch.arange(h, device=A.device, dtype=A.dtype) + 0.5) / h - 0.5
        A = torch.cat([A * tau.view(1, 1, h, 1, 1) ** k for k in range(ROW_TIME_DEGREE + 1)], dim=-1)
    m = A.shape[-1]
    A = A.reshape(n, -1, m)  # (N, 2hw, 6 (degree + 1))
    b = b.reshape(n, -1)
    wts = torch.ones_like(b) if weight is None else weight.expand(n, 2, h, w).reshape(n, -1)
    AtA = torch.einsum("npi,np,npj->nij", A, wts, A) + RIDGE * torch.eye(m, device=A.device)
    Atb = torch.einsum("npi,np,np->ni", A, wts, b)
    return torch.linalg.solve(AtA, Atb)[:, :6]


def ego_from_dense(field_px: torch.Tensor, log_depth: torch.Tensor, exposure_s: torch.Tensor, focal_px: float,
                   width_px: int, height_px: int, weight: torch.Tensor | None = None,
                   readout_s: float = 0.0) -> torch.Tensor:
    """(N, 6) in the targets' units (vx, vy, vz m/s; wx, wy, wz deg/s) from a field (N, 2, h, w) px and log depth
    (N, 1, h, w): the solve a motion_field model ends in, and the oracle's (the true field and depth)."""
    vw = solve_ego_motion(field_px, log_depth.clamp(-5, 8).exp(), exposure_s, focal_px, width_px, height_px, weight,
                          readout_s)
    return torch.cat([vw[:, :3], torch.rad2deg(vw[:, 3:])], dim=1)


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


FIELD_WEIGHT = 1.0  # px of field error against one normalised unit of velocity error
DEPTH_WEIGHT = 1.0  # log-depth error


def dense_targets(labels: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Dense labels (N, 3, H, W) (du_px, dv_px, depth_m at render size) -> (N, 4, h, w) at 1/4 of the input size:
    field in input px, log depth, and where the depth is known (the sky's is not)."""
    n, _, H, W = labels.shape
    h, w = max(1, size_hw[0] // OUTPUT_STRIDE), max(1, size_hw[1] // OUTPUT_STRIDE)
    field = labels[:, :2] * torch.tensor([size_hw[1] / W, size_hw[0] / H]).view(1, 2, 1, 1)
    depth = labels[:, 2:]
    known = torch.isfinite(depth) & (depth > 0)
    logz = torch.where(known, depth.clamp_min(1e-3).log(), torch.zeros_like(depth))
    cover = F.adaptive_avg_pool2d(known.float(), (h, w))
    logz = F.adaptive_avg_pool2d(logz, (h, w)) / cover.clamp_min(1e-6)
    return torch.cat([F.adaptive_avg_pool2d(field, (h, w)), logz, (cover > 0.5).float()], dim=1)


def mirror_dense(dense: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """Dense targets (N, 4, h, w) of a batch with the mirrored frames (flip (N,) bool) mirrored: x flipped, du negated."""
    if not flip.any():
        return dense
    m = dense.flip(-1) * torch.tensor([-1.0, 1.0, 1.0, 1.0]).view(1, 4, 1, 1)
    return torch.where(flip.view(-1, 1, 1, 1), m, dense)


def motion_field_loss(model: MotionFieldNet, dense_pred: torch.Tensor, y_norm: torch.Tensor, dense: torch.Tensor,
                      exposure_s: torch.Tensor, signed: bool) -> torch.Tensor:
    """Velocity (normalised, Euclidean), field (px, L1) and log-depth (L1 where known) losses of a batch.

    Unsigned (a global shutter): the velocity loss is the lesser of v and -v's, the field loss the lesser of f and -f's.
    """
    field, logz = dense_pred[:, :2].float(), dense_pred[:, 2:].float()
    vhat = (model.solve(dense_pred.float(), exposure_s) - model.target_mean) / model.target_std
    err = velocity_loss(vhat, y_norm, model.target_mean, model.target_std, signed)
    known = dense[:, 3:]
    if signed:
        loss_f = (field - dense[:, :2]).abs().mean()
    else:
        loss_f = sign_invariant_field_loss(field, dense[:, :2])
    loss_z = ((logz - dense[:, 2:3]).abs() * known).sum() / known.sum().clamp_min(1.0)
    return err + FIELD_WEIGHT * loss_f + DEPTH_WEIGHT * loss_z


def velocity_loss(pred_norm: torch.Tensor, y_norm: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                  signed: bool = True) -> torch.Tensor:
    """The study's Euclidean loss on normalised outputs (N, D); unsigned: per frame the lesser of pred's and of the
    loss of the negated prediction in target units ((-(p std + mean) - mean) / std once normalised)."""
    err = 0.5 * (pred_norm - y_norm).pow(2).sum(dim=1)
    if not signed:
        err = torch.minimum(err, 0.5 * (-pred_norm - 2 * mean / std - y_norm).pow(2).sum(dim=1))
    return err.mean()
