"""Ego-motion from one blurred frame through its motion field: a VGG16 trunk and a light decoder predict the blur's
field and the depth at 1/4 resolution (1/2 with the U-Net decoder), and a least-squares solve of the motion-field
equations (velnet.ego_solve) gives the six camera-frame velocities (vx, vy, vz in m/s; wx, wy, wz in rad/s).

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

from .config import DECODER_STRIDES, ModelConfig
from .ego_solve import (
    LOG_DEPTH_MAX,
    LOG_DEPTH_MIN,
    ego_from_dense,
    shrink_axes,
    signed_by,
    solve_map_temperatures,
    undouble,
)
from .errors import VelnetError
from .model import VelocityVGG, build_model

OUTPUT_STRIDE = DECODER_STRIDES["pyramid"]  # the default decoder's output stride (ModelConfig.dense_stride)
LOG_VAR_MIN, LOG_VAR_MAX = -12.0, 12.0  # the field variances a model may state, log px^2
WEAK_PRIOR = 100.0  # the frame's own estimate is solved under the prior this many times wider (a regulariser)


MAX_FOCAL_PX = 1e5  # a checkpoint's focal length: beyond any camera velnet reads (a 2048 px frame at 1 deg)


class MotionFieldNet(VelocityVGG):
    """forward(x (N, 3, H, W) in [0, 1], exposure_s (N,) s) -> (N, 6) normalised ego-velocities (the study's targets).

    The study's VGG16 blocks 1-4 at the configured width; a decoder (cfg.decoder: a light pyramid on blocks 2-4 to
    1/4 resolution, or a U-Net on blocks 1-4 to 1/2) to the field (2, px over the exposure at the input's scale) and
    log depth (1, log m) at 1/cfg.dense_stride resolution (`dense`), and
    a variance head to each field vector's log variance (1, log px^2 a component); the solve of the motion-field
    equations with the camera's focal length and readout (set from the training data) and the frame's exposure:
    per axis the frame's estimate combined with the training set's prior on (v, w) (`posterior`), where an axis
    the frame does not narrow answers the prior. `trunk` is the dense output (N, 4, h, w), `head` the solve:
    what calibration caches.
    """

    def __init__(self, cfg: ModelConfig, n_outputs: int = 6):
        super().__init__(cfg, n_outputs)
        # Blocks 1-4 only: block 5 and the regression head are not used (the solve replaces them).
        pools = [i for i, m in enumerate(self.vgg.features) if isinstance(m, nn.MaxPool2d)]
        self.vgg.features = self.vgg.features[:pools[3] + 1]
        del self.vgg.classifier
        chans = [m.out_channels for m in self.vgg.features if isinstance(m, nn.Conv2d)]
        c1, c2, c3, c4 = chans[1], chans[3], chans[6], chans[9]
        mid = max(16, c2)
        if cfg.decoder == "unet":
            self.unet = UNetDecoder((c1, c2, c3, c4), mid)
        else:
            self.lateral = nn.ModuleList([nn.Conv2d(c, mid, 1) for c in (c2, c3, c4)])
        self.decode = nn.Sequential(nn.Conv2d(mid, mid, 3, padding=1), nn.ReLU(), nn.Conv2d(mid, 3, 3, padding=1))
        # The field's log variance reads the decoder's features detached: its loss (a Gaussian likelihood of the
        # field's error) must not move the features the field and depth losses form (with a loss that lets faint
        # pixels go, the field did not form: field_losses.motion_field_loss).
        self.variance = nn.Sequential(nn.Conv2d(mid, mid, 3, padding=1), nn.ReLU(), nn.Conv2d(mid, 1, 3, padding=1))
        # The camera the solve assumes (focal length and image size in px of the network's input): train sets it
        # from the dataset, the checkpoint keeps it.
        self.register_buffer("focal_px", torch.tensor(38.0))
        self.register_buffer("input_wh", torch.tensor([64.0, 64.0]))
        self.register_buffer("readout_s", torch.tensor(0.0))  # a rolling shutter's (0: global), from the data too
        # 1: the dense field is the doubled-angle form and the solve lifted (a sign-invariant model); 0: signed.
        self.register_buffer("doubled_angle", torch.tensor(int(cfg.sign_invariant)))
        # The prior of the posterior solve, in the targets' units (m/s, deg/s): the training labels' mean is
        # target_mean, their covariance this (train sets both).
        self.register_buffer("prior_cov", torch.eye(n_outputs))
        # 1: the solve is the posterior (`posterior`): the frame's own estimate, its variance per axis times
        # axis_var_scale (fitted on the validation split: the decoder's errors are correlated over pixels and with
        # its depth, so the variance head's pixels taken as independent overstate what a frame holds, and on some
        # axes far more than on others), combined with the prior; 0: a least-squares solve (older checkpoints).
        self.register_buffer("posterior_solve", torch.tensor(1))
        self.register_buffer("axis_var_scale", torch.ones(n_outputs))
        # Through a global shutter, the temperature of the field's sign evidence (ego_solve.solve_map): 0 takes the
        # more probable sign outright; above 0 both signs mix (fitted beside axis_var_scale).
        self.register_buffer("sign_temperature", torch.tensor(0.0))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        """A checkpoint from before the solve knew the row timing, the doubled angle or a prior solves as it was
        trained: a global shutter's least-squares solve of a signed field (its variance head left as built)."""
        state_dict.setdefault(prefix + "readout_s", torch.tensor(0.0))
        state_dict.setdefault(prefix + "doubled_angle", torch.tensor(0))
        state_dict.pop(prefix + "field_var_scale", None)  # a development checkpoint's one scale for every axis
        state_dict.setdefault(prefix + "axis_var_scale", torch.ones_like(self.axis_var_scale))
        state_dict.setdefault(prefix + "sign_temperature", torch.tensor(0.0))
        if prefix + "posterior_solve" not in state_dict:
            state_dict[prefix + "posterior_solve"] = torch.tensor(0)
            std = state_dict.get(prefix + "target_std", self.target_std)
            state_dict.setdefault(prefix + "prior_cov", torch.diag(std.float() ** 2))
            for name, t in self.variance.state_dict().items():
                state_dict.setdefault(prefix + "variance." + name, t)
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
        `doubled_angle`) and log depth (N, 1, h, w), h = H / cfg.dense_stride."""
        out = self.trunk(x)
        return out[:, :2], out[:, 2:3]

    def _dense_from_blocks(self, blocks: list[torch.Tensor]) -> torch.Tensor:
        """(N, 4, h, w) field, log depth and the field's log variance from the conv blocks' outputs, h = H /
        cfg.dense_stride."""
        if hasattr(self, "unet"):
            h = self.unet(blocks[:4])
        else:
            b2, b3, b4 = blocks[1:4]
            h = F.relu(sum(_resized(lat(b), b2.shape[-2:]) for lat, b in zip(self.lateral, (b2, b3, b4))))
        return torch.cat([self.decode(h), self.variance(h.detach())], dim=1)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The dense prediction (N, 4, h, w): field (2, px), log depth (1, log m), the field's log variance (1)."""
        return self._dense_from_blocks(self.block_outputs(x))

    def trunk_from_blocks(self, blocks: list[torch.Tensor], last: torch.Tensor) -> torch.Tensor:
        """trunk()'s dense prediction (N, 4, h, w) from one conv pass."""
        return self._dense_from_blocks(blocks)

    def solve(self, dense: torch.Tensor, exposure_s: torch.Tensor) -> torch.Tensor:
        """(N, 6) ego-velocity in target units (m/s, deg/s) from a dense prediction (N, 4, h, w) and exposures (N,) s:
        the posterior's answer (posterior), or an older checkpoint's least-squares solve."""
        if bool(self.posterior_solve):
            return self.posterior(dense, exposure_s)[0]
        return self._least_squares(dense, exposure_s)

    def _least_squares(self, dense: torch.Tensor, exposure_s: torch.Tensor) -> torch.Tensor:
        """(N, 6) target units: the least-squares solve of the predicted field (lifted where `doubled_angle`)."""
        w, h = (int(v) for v in self.input_wh.tolist())
        return ego_from_dense(dense[:, :2].float(), dense[:, 2:3].float(), exposure_s.float(), float(self.focal_px),
                              w, h, readout_s=float(self.readout_s), lifted=bool(self.doubled_angle))

    def field_var_px2(self, dense: torch.Tensor) -> torch.Tensor:
        """(N, 1, h, w) px^2: each field component's error variance as the variance head states it."""
        return dense[:, 3:4].float().clamp(LOG_VAR_MIN, LOG_VAR_MAX).exp()

    def frame_estimate(self, dense: torch.Tensor, exposure_s: torch.Tensor,
                       sign_temperature: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(estimate, sd), each (N, 6) in target units: what the frame alone says of (v, w), the field's equations
        weighted by the variance head's variances (ego_solve.solve_map under the training prior widened
        WEAK_PRIOR-fold in sd, so that a frame without exposure or an axis the field does not depend on is defined:
        it returns about the prior's mean at WEAK_PRIOR times its width). Through a global shutter, the field's two
        signs weighed by the prior (a walker moves forwards) at the model's sign_temperature unless one is given:
        at 0 the more probable sign, else their mixture."""
        t = float(self.sign_temperature) if sign_temperature is None else float(sign_temperature)
        return self.frame_estimates(dense, exposure_s, (t,))[0]

    def frame_estimates(self, dense: torch.Tensor, exposure_s: torch.Tensor, temperatures: tuple[float, ...]
                        ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """frame_estimate's (estimate, sd) at each sign temperature, the field signed and its equations solved once."""
        e = exposure_s.float()
        w, h = (int(v) for v in self.input_wh.tolist())
        to_si = torch.tensor([1.0, 1.0, 1.0] + [math.pi / 180] * 3, device=dense.device)
        mean0 = self.target_mean.float() * to_si
        cov0 = self.prior_cov.float() * to_si[:, None] * to_si[None, :] * WEAK_PRIOR ** 2
        # The sign's start reads the field over a positive exposure: a frame without one holds nothing (its
        # design is 0), whichever sign its field gets.
        field = self.signed_field_px(dense.float(), e.clamp_min(1e-6), least_squares=True).float()
        depth = dense[:, 2:3].float().clamp(LOG_DEPTH_MIN, LOG_DEPTH_MAX).exp()
        solved = solve_map_temperatures(field, depth, e, float(self.focal_px), w, h, mean0, cov0,
                                        self.field_var_px2(dense), None, float(self.readout_s),
                                        not self.sign_in_frame, tuple(temperatures))
        return [(mean / to_si, cov.diagonal(dim1=1, dim2=2).clamp_min(0).sqrt() / to_si) for mean, cov in solved]

    def posterior(self, dense: torch.Tensor, exposure_s: torch.Tensor, axis_var_scale: torch.Tensor | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(value, sd, observable), each (N, 6), in target units (m/s, deg/s): per axis the frame's estimate
        (frame_estimate), its variance times axis_var_scale (the model's unless given: what
        posterior.fit_posterior searches), combined with the training set's prior (ego_solve.shrink_axes); an
        axis the frame does not narrow below OBSERVABLE_SHRINK of the prior's width answers the prior's mean and
        width, observable False."""
        est, sd = self.frame_estimate(dense, exposure_s)
        scale = self.axis_var_scale if axis_var_scale is None else axis_var_scale
        return shrink_axes(est, sd, self.target_mean.float(), self.prior_cov.diagonal().float().sqrt(),
                           scale.to(est))

    def signed_field_px(self, dense: torch.Tensor, exposure_s: torch.Tensor,
                        least_squares: bool = False) -> torch.Tensor:
        """The field (N, 2, h, w) px of a dense prediction with one sign a frame: the signed field, or the doubled-
        angle form's re-signed to agree with the frame's solve (of its two signs, the one solve() returns; with
        least_squares, the least-squares solve's, which the posterior starts from)."""
        if not bool(self.doubled_angle):
            return dense[:, :2]
        vw = self._least_squares(dense, exposure_s) if least_squares else self.solve(dense, exposure_s)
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
        dense prediction (N, 4, h, w) (what training's losses read, through DDP's forward)."""
        return self.trunk(x) if exposure_s is None else self.head(self.trunk(x), exposure_s)


def _resized(x: torch.Tensor, size) -> torch.Tensor:
    """x (N, C, h, w) bilinearly resized to size (h', w'), or x where it is that size."""
    return x if x.shape[-2:] == size else F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class UNetDecoder(nn.Module):
    """forward(blocks: VGG blocks 1-4's outputs at 1/2 ... 1/16) -> (N, mid, H/2, W/2) features: from block 4 down,
    each level's features upsampled to the next block's size, concatenated with it and fused by two 3x3 convs (a
    U-Net's skips), so the output keeps block 1's resolution and the deep blocks' reach."""

    def __init__(self, chans: tuple[int, int, int, int], mid: int):
        super().__init__()
        c1, c2, c3, c4 = chans
        self.top = nn.Conv2d(c4, mid, 1)
        self.fuse = nn.ModuleList([nn.Sequential(nn.Conv2d(mid + c, mid, 3, padding=1), nn.ReLU(),
                                                 nn.Conv2d(mid, mid, 3, padding=1), nn.ReLU())
                                   for c in (c3, c2, c1)])

    def forward(self, blocks: list[torch.Tensor]) -> torch.Tensor:
        """(N, mid, h1, w1) at block 1's size from the four blocks' outputs."""
        h = F.relu(self.top(blocks[3]))
        for fuse, skip in zip(self.fuse, (blocks[2], blocks[1], blocks[0])):
            h = fuse(torch.cat([_resized(h, skip.shape[-2:]), skip], dim=1))
        return h


def build_network(cfg: ModelConfig, n_outputs: int = 1) -> VelocityVGG:
    """The network a ModelConfig names: the study's regressor (velnet.model.build_model) or the motion-field one."""
    if cfg.head == "motion_field":
        return MotionFieldNet(cfg, n_outputs)
    return build_model(cfg, n_outputs)


def dense_targets(labels: torch.Tensor, size_hw: tuple[int, int], stride: int = OUTPUT_STRIDE) -> torch.Tensor:
    """Dense labels (N, 3, H, W) (du_px, dv_px, depth_m at render size) -> (N, 3, h, w) at 1/stride of the input size
    (a model's cfg.dense_stride):
    the field in input px and the log depth of the block's mean inverse depth (the field is linear in 1/Z, so that
    is the depth the block's mean field obeys; the sky, at 1/Z = 0, gets the far end LOG_DEPTH_MAX and its
    rotation-only field counts in the solve like any other block's)."""
    n, _, H, W = labels.shape
    h, w = max(1, size_hw[0] // stride), max(1, size_hw[1] // stride)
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
