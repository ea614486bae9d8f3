"""Ego-motion from one blurred frame through its motion field: a VGG16 trunk and a light decoder predict the blur's
field and the depth at 1/4 resolution, and a least-squares solve of the motion-field equations (velnet.ego_solve)
gives the six camera-frame velocities (vx, vy, vz in m/s; wx, wy, wz in rad/s).

Through a global shutter a blur streak has no direction: a sign-invariant model predicts the field's doubled-angle
form g = |f| (cos 2a, sin 2a) (a the field's angle: the same for f and -f, so each pixel is read locally, with no
sign to agree on across the frame) and solves it lifted; the velocity is scored up to one global sign. (A signed
field with a sign-invariant loss collapsed: a pixel that cannot see the sign predicts 0, the L1 loss's median of
+-f.)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig
from .ego_solve import LOG_DEPTH_MAX, LOG_DEPTH_MIN, doubled, ego_from_dense, signed_by, undouble
from .errors import VelnetError
from .model import VelocityVGG, build_model

OUTPUT_STRIDE = 4  # the decoder's output is 1/4 of the input resolution


MAX_FOCAL_PX = 1e5  # a checkpoint's focal length: beyond any camera velnet reads (a 2048 px frame at 1 deg)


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
        # 1: the dense field is the doubled-angle form and the solve lifted (a sign-invariant model); 0: signed.
        self.register_buffer("doubled_angle", torch.tensor(int(cfg.sign_invariant)))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        """A checkpoint from before the solve knew the row timing or the doubled angle solves as it was trained:
        a global shutter's solve of a signed field."""
        state_dict.setdefault(prefix + "readout_s", torch.tensor(0.0))
        state_dict.setdefault(prefix + "doubled_angle", torch.tensor(0))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @property
    def sign_in_frame(self) -> bool:
        """Whether one frame holds the six-vector's sign: a signed field through a rolling shutter (its rows' times
        shear the field); through a global shutter the answer is the vector or its negative."""
        return not bool(self.doubled_angle) and float(self.readout_s) > 0

    def camera_error(self, cfg) -> str | None:
        """Why the camera buffers cannot be the ones training set for a model of Config cfg, or None: the solve reads
        them as they are, so a flipped focal length or a lifted solve of a signed field would answer silently."""
        f, readout, doubled = float(self.focal_px), float(self.readout_s), float(self.doubled_angle)
        wh = [float(v) for v in self.input_wh.tolist()]
        if not math.isfinite(f) or not 1.0 <= f <= MAX_FOCAL_PX:
            return f"focal_px {f:g} is not a focal length in [1, {MAX_FOCAL_PX:g}] px"
        if wh != [float(cfg.data.image_width), float(cfg.data.image_height)]:
            return (f"input_wh {wh} is not the input size {cfg.data.image_width}x{cfg.data.image_height} of its "
                    "config")
        if not math.isfinite(readout) or not 0.0 <= readout <= 1.0:
            return f"readout_s {readout:g} is not a readout time in [0, 1] s"
        if doubled != float(cfg.model.sign_invariant):
            return (f"doubled_angle {doubled:g} contradicts the config's sign_invariant = "
                    f"{str(cfg.model.sign_invariant).lower()}")
        return None

    @property
    def fc7_dim(self) -> int:
        """No fc7: the features a motion-field model has are its conv blocks."""
        raise VelnetError("a motion_field model has no fc7 layer; read its conv blocks (conv3, conv4)")

    def fc7(self, x, pre_relu=False, exposure_s=None):
        """No fc7 (see fc7_dim)."""
        return self.fc7_dim

    def dense(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Field (N, 2, h, w) px over the exposure at the input's scale (its doubled-angle form where
        `doubled_angle`) and log depth (N, 1, h, w), h = H / 4."""
        return self._dense_from_blocks(self.block_outputs(x))

    def _dense_from_blocks(self, blocks: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """dense()'s output from the conv blocks' outputs (block_outputs)."""
        b2, b3, b4 = blocks[1:4]
        size = b2.shape[-2:]
        h = sum(F.interpolate(lat(b), size=size, mode="bilinear", align_corners=False) if b.shape[-2:] != size
                else lat(b) for lat, b in zip(self.lateral, (b2, b3, b4)))
        out = self.decode(F.relu(h))
        return out[:, :2], out[:, 2:]

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The dense prediction (N, 3, h, w): field and log depth."""
        return torch.cat(self.dense(x), dim=1)

    def trunk_from_blocks(self, blocks: list[torch.Tensor], last: torch.Tensor) -> torch.Tensor:
        """trunk()'s dense prediction (N, 3, h, w) from one conv pass."""
        return torch.cat(self._dense_from_blocks(blocks), dim=1)

    def solve(self, dense: torch.Tensor, exposure_s: torch.Tensor) -> torch.Tensor:
        """(N, 6) ego-velocity in target units (m/s, deg/s) from a dense prediction (N, 3, h, w) and exposures (N,) s."""
        w, h = (int(v) for v in self.input_wh.tolist())
        return ego_from_dense(dense[:, :2].float(), dense[:, 2:3].float(), exposure_s.float(), float(self.focal_px),
                              w, h, readout_s=float(self.readout_s), lifted=bool(self.doubled_angle))

    def signed_field_px(self, dense: torch.Tensor, exposure_s: torch.Tensor) -> torch.Tensor:
        """The field (N, 2, h, w) px of a dense prediction with one sign a frame: the signed field, or the doubled-
        angle form's re-signed to agree with the frame's solve (of its two signs, the one solve() returns)."""
        if not bool(self.doubled_angle):
            return dense[:, :2]
        vw = self.solve(dense, exposure_s)
        vw = torch.cat([vw[:, :3], torch.deg2rad(vw[:, 3:])], dim=1)
        w, h = (int(v) for v in self.input_wh.tolist())
        depth = dense[:, 2:3].clamp(LOG_DEPTH_MIN, LOG_DEPTH_MAX).exp()
        return signed_by(dense[:, :2], vw, depth, float(self.focal_px), w, h)

    def field_px(self, dense: torch.Tensor) -> torch.Tensor:
        """The field (N, 2, h, w) px of a dense prediction; from the doubled-angle form, each pixel's of its two signs
        that points rightwards (what a global shutter can tell)."""
        return undouble(dense[:, :2]) if bool(self.doubled_angle) else dense[:, :2]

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


def sign_invariant_field_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over frames of the lesser of the L1 losses of pred and of -pred against target (N, 2, h, w)."""
    m = torch.ones_like(target[:, :1]) if mask is None else mask
    denom = m.sum(dim=(1, 2, 3)).clamp_min(1.0) * 2
    plus = ((pred - target).abs() * m).sum(dim=(1, 2, 3)) / denom
    minus = ((pred + target).abs() * m).sum(dim=(1, 2, 3)) / denom
    return torch.minimum(plus, minus).mean()


# The velocity's loss through the solve, against one normalised unit of error. Off: with it the field never forms
# (its correlation with the true field 0.04-0.22 at weights 1 and 0.1, 0.82 without, the depth as poor as a
# constant's; a 64 px hand-held render's validation split, width 0.25, 20 epochs): the dense losses train the
# network and the solve reads its output.
VELOCITY_WEIGHT = 0.0
FIELD_WEIGHT = 1.0  # px^2 of field error
DEPTH_WEIGHT = 1.0  # log-depth error


def dense_targets(labels: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Dense labels (N, 3, H, W) (du_px, dv_px, depth_m at render size) -> (N, 3, h, w) at 1/4 of the input size:
    the field in input px and the log depth of the block's mean inverse depth (the field is linear in 1/Z, so that
    is the depth the block's mean field obeys; the sky, at 1/Z = 0, gets the far end LOG_DEPTH_MAX and its
    rotation-only field counts in the solve like any other block's)."""
    n, _, H, W = labels.shape
    h, w = max(1, size_hw[0] // OUTPUT_STRIDE), max(1, size_hw[1] // OUTPUT_STRIDE)
    field = labels[:, :2] * torch.tensor([size_hw[1] / W, size_hw[0] / H]).view(1, 2, 1, 1)
    depth = labels[:, 2:]
    inv = torch.where(torch.isfinite(depth) & (depth > 0), 1.0 / depth.clamp_min(1e-3), torch.zeros_like(depth))
    logz = -F.adaptive_avg_pool2d(inv, (h, w)).clamp_min(math.exp(-LOG_DEPTH_MAX)).log()
    return torch.cat([F.adaptive_avg_pool2d(field, (h, w)), logz], dim=1)


def mirror_dense(dense: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """Dense targets (N, 3, h, w) of a batch with the mirrored frames (flip (N,) bool) mirrored: x flipped, du negated."""
    if not flip.any():
        return dense
    m = dense.flip(-1) * torch.tensor([-1.0, 1.0, 1.0]).view(1, 3, 1, 1)
    return torch.where(flip.view(-1, 1, 1, 1), m, dense)


def motion_field_loss(model: MotionFieldNet, dense_pred: torch.Tensor, y_norm: torch.Tensor, dense: torch.Tensor,
                      exposure_s: torch.Tensor, signed: bool) -> torch.Tensor:
    """Velocity (normalised, Euclidean; VELOCITY_WEIGHT), field (px^2, squared error) and log-depth (L1) losses.

    The field's loss is a squared error: under L1 a pixel whose blur is faint predicts the median of its
    possibilities, 0, and the field never forms (measured: a correlation of 0.07 with the true field after 30
    epochs, 0.84 under L2). Unsigned (a global shutter): the velocity loss is the lesser of v and -v's, the field's
    on its doubled-angle form (or, for a model from before it, the lesser of f's and -f's).
    """
    field, logz = dense_pred[:, :2].float(), dense_pred[:, 2:].float()
    err = 0.0
    if VELOCITY_WEIGHT:
        vhat = (model.solve(dense_pred.float(), exposure_s) - model.target_mean) / model.target_std
        err = velocity_loss(vhat, y_norm, model.target_mean, model.target_std, signed)
    if bool(model.doubled_angle):
        loss_f = (field - doubled(dense[:, :2])).pow(2).mean()
    elif signed:
        loss_f = (field - dense[:, :2]).pow(2).mean()
    else:
        loss_f = sign_invariant_field_loss(field, dense[:, :2])
    loss_z = (logz - dense[:, 2:3]).abs().mean()
    return VELOCITY_WEIGHT * err + FIELD_WEIGHT * loss_f + DEPTH_WEIGHT * loss_z


def velocity_loss(pred_norm: torch.Tensor, y_norm: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                  signed: bool = True) -> torch.Tensor:
    """The study's Euclidean loss on normalised outputs (N, D); unsigned: per frame the lesser of pred's and of the
    loss of the negated prediction in target units ((-(p std + mean) - mean) / std once normalised)."""
    err = 0.5 * (pred_norm - y_norm).pow(2).sum(dim=1)
    if not signed:
        err = torch.minimum(err, 0.5 * (-pred_norm - 2 * mean / std - y_norm).pow(2).sum(dim=1))
    return err.mean()
