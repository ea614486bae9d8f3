"""What a motion-field network (velnet.motion_field) trains against: its field, depth and variance-head losses,
and a second stage's velocity loss through the solve and sign-contrast loss, with their validation forms."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .ego_solve import doubled, motion_of, shrink_axes
from .motion_field import LOG_VAR_MAX, LOG_VAR_MIN, MotionFieldNet


def sign_invariant_field_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over frames of the lesser of the L1 losses of pred and of -pred against target (N, 2, h, w)."""
    m = torch.ones_like(target[:, :1]) if mask is None else mask
    denom = m.sum(dim=(1, 2, 3)).clamp_min(1.0) * 2
    plus = ((pred - target).abs() * m).sum(dim=(1, 2, 3)) / denom
    minus = ((pred + target).abs() * m).sum(dim=(1, 2, 3)) / denom
    return torch.minimum(plus, minus).mean()


# The dense losses' weights; the velocity loss's is train.velocity_weight (0 unless a second stage: the field
# never forms under it from scratch).
FIELD_WEIGHT = 1.0  # px^2 of field error
DEPTH_WEIGHT = 1.0  # log-depth error
VARIANCE_WEIGHT = 1.0  # the variance head's likelihood: it reads detached features, so its weight moves nothing else


def motion_field_loss(model: MotionFieldNet, dense_pred: torch.Tensor, y_norm: torch.Tensor, dense: torch.Tensor,
                      exposure_s: torch.Tensor, signed: bool, tcfg=None) -> torch.Tensor:
    """Field (px^2, squared error), log-depth (L1) and variance-head losses, and with a TrainConfig tcfg its second
    stage's: the velocity through the solve (solve_loss on tcfg.velocity_solve, at tcfg.velocity_weight) and the sign
    contrast (sign_contrast_loss, at tcfg.sign_contrast_weight).

    The field's loss is a squared error: under L1 a pixel whose blur is faint predicts the median of its
    possibilities, 0, and the field never forms (measured: a correlation of 0.07 with the true field after 30
    epochs, 0.84 under L2). Unsigned (a global shutter): the velocity loss is the lesser of v and -v's, the field's
    on its doubled-angle form (or, for a model from before it, the lesser of f's and -f's).
    """
    loss_f, loss_z, loss_v = dense_losses(model, dense_pred, dense, signed)
    loss = FIELD_WEIGHT * loss_f + DEPTH_WEIGHT * loss_z + VARIANCE_WEIGHT * loss_v
    if tcfg is not None and tcfg.velocity_weight:
        loss = loss + tcfg.velocity_weight * solve_loss(model, dense_pred, y_norm, exposure_s, signed,
                                                        tcfg.velocity_solve)
    if tcfg is not None and tcfg.sign_contrast_weight:
        v_mps = y_norm[:, :3] * model.target_std[:3] + model.target_mean[:3]
        loss = loss + tcfg.sign_contrast_weight * sign_contrast_loss(model, dense_pred, dense, v_mps, exposure_s)
    return loss


def travel_flipped(model: MotionFieldNet, dense: torch.Tensor, v_mps: torch.Tensor, exposure_s: torch.Tensor
                   ) -> torch.Tensor:
    """Dense targets (N, 3, h, w) with their field less twice its travel's part (v_mps (N, 3) through the targets'
    depth over each exposure (N,) s): the field of (-v, w), whose lines are those of the wrong relative sign of v and
    w (up to the motion's change over the exposure)."""
    w, h = (int(v) for v in model.input_wh.tolist())
    vw = torch.cat([v_mps.float(), torch.zeros_like(v_mps.float())], dim=1)
    trans = motion_of(vw, dense[:, 2:3].float().exp(), float(model.focal_px), w, h)
    trans = trans * float(model.focal_px) * exposure_s.float().reshape(-1, 1, 1, 1)
    return torch.cat([dense[:, :2] - 2 * trans, dense[:, 2:3]], dim=1)


SIGN_CONTRAST_SHARPNESS = 4.0  # the logistic's slope on the normalised difference (-1 at the true lines, +1 at the flipped)


def sign_contrast_loss(model: MotionFieldNet, dense_pred: torch.Tensor, dense: torch.Tensor, v_mps: torch.Tensor,
                       exposure_s: torch.Tensor) -> torch.Tensor:
    """A doubled-angle model's lines (dense_pred (N, 4, h, w)) nearer the true field's (dense (N, 3, h, w)) than
    the travel-flipped field's (travel_flipped, from v_mps (N, 3) and exposures (N,) s): per frame the logistic loss
    of (d_true - d_flipped) / d_gap, the squared distances (cell means) of the prediction to each and of the two
    apart; frames whose travel moves no pixel leave it out."""
    g = dense_pred[:, :2].float()
    t, a = doubled(dense[:, :2].float()), doubled(travel_flipped(model, dense, v_mps, exposure_s)[:, :2])
    d_t, d_a, gap = ((x - y).pow(2).mean(dim=(1, 2, 3)) for x, y in ((g, t), (g, a), (t, a)))
    keep = gap > 1e-6
    if not keep.any():
        return g.sum() * 0.0
    return F.softplus(SIGN_CONTRAST_SHARPNESS * (d_t - d_a)[keep] / gap[keep]).mean()


def solve_loss(model: MotionFieldNet, dense_pred: torch.Tensor, y_norm: torch.Tensor, exposure_s: torch.Tensor,
               signed: bool, through: str = "frame") -> torch.Tensor:
    """The velocity loss through the solve (velocity_loss's Euclidean) of a dense prediction (N, 4, h, w) and
    exposures (N,) s against normalised targets y_norm (N, 6): on the frame's estimate (frame_estimate at sign
    temperature 0) or, through "posterior", on that estimate shrunk towards the prior at the model's variance scales
    (posterior's answer). The variance head's output is detached: it weighs the field's equations, and only its own
    likelihood trains it."""
    dense_pred = torch.cat([dense_pred[:, :3], dense_pred[:, 3:].detach()], dim=1).float()
    est, sd = model.frame_estimate(dense_pred, exposure_s, sign_temperature=0.0)
    if through == "posterior":
        est = shrink_axes(est, sd, model.target_mean.float(), model.prior_cov.diagonal().float().sqrt(),
                          model.axis_var_scale.to(est))[0]
    vhat = (est - model.target_mean) / model.target_std
    return velocity_loss(vhat, y_norm, model.target_mean, model.target_std, signed)


def dense_losses(model: MotionFieldNet, dense_pred: torch.Tensor, dense: torch.Tensor, signed: bool
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | float]:
    """(field, log-depth, variance-head) losses of a dense prediction (N, 4, h, w) against dense targets."""
    field, logz = dense_pred[:, :2].float(), dense_pred[:, 2:3].float()
    loss_v = 0.0
    if bool(model.doubled_angle) or signed:
        target = doubled(dense[:, :2]) if bool(model.doubled_angle) else dense[:, :2]
        sq = (field - target).pow(2)
        loss_f = sq.mean()
        if dense_pred.shape[1] > 3:
            loss_v = field_variance_loss(dense_pred[:, 3:4].float(), sq.detach())
    else:
        loss_f = sign_invariant_field_loss(field, dense[:, :2])
    return loss_f, (logz - dense[:, 2:3]).abs().mean(), loss_v


def dense_validation_loss(model: MotionFieldNet, dense_pred: torch.Tensor, dense: torch.Tensor, signed: bool) -> float:
    """The field and depth losses (what the network trains) of dense predictions (N, 4, h, w) of the validation
    frames against their dense targets (N, 3, h, w): what a motion_field model's best epoch is chosen by."""
    loss_f, loss_z, _ = dense_losses(model, dense_pred, dense.to(dense_pred.device), signed)
    return float(FIELD_WEIGHT * loss_f + DEPTH_WEIGHT * loss_z)


def solve_validation_loss(model: MotionFieldNet, dense_pred: torch.Tensor, y: torch.Tensor, exposure_s: torch.Tensor,
                          signed: bool, through: str = "frame", batch: int = 256) -> float:
    """solve_loss over the validation frames (dense predictions (N, 4, h, w), targets y (N, 6) in target units,
    exposures (N,) s), the mean of its batches weighted by their frames."""
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(y), batch):
            d = dense_pred[i:i + batch]
            yn = (y[i:i + batch].to(d.device).float() - model.target_mean) / model.target_std
            total += float(solve_loss(model, d, yn, exposure_s[i:i + batch].to(d.device), signed, through)) * len(d)
    return total / max(1, len(y))


def field_variance_loss(log_var: torch.Tensor, sq_err_px2: torch.Tensor) -> torch.Tensor:
    """The Gaussian negative log likelihood (a constant left out, per field component) of the field's squared
    errors sq_err_px2 (N, 2, h, w) px^2 under each pixel's stated variance exp(log_var) (N, 1, h, w): least where
    the stated variance is each pixel's expected squared error."""
    s = log_var.clamp(LOG_VAR_MIN, LOG_VAR_MAX)
    return 0.5 * (sq_err_px2 * torch.exp(-s) + s).mean()


def velocity_loss(pred_norm: torch.Tensor, y_norm: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                  signed: bool = True) -> torch.Tensor:
    """The study's Euclidean loss on normalised outputs (N, D); unsigned: per frame the lesser of pred's and of the
    loss of the negated prediction in target units ((-(p std + mean) - mean) / std once normalised)."""
    err = 0.5 * (pred_norm - y_norm).pow(2).sum(dim=1)
    if not signed:
        err = torch.minimum(err, 0.5 * (-pred_norm - 2 * mean / std - y_norm).pow(2).sum(dim=1))
    return err.mean()
