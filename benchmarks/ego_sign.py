"""A global shutter's sign: the sure sign against the two signs' mixture, on the same motion-field checkpoints.

    python -m benchmarks.ego_sign [CKPT ...] --data DIR [--split test] [--min-blur-px 3]

Each checkpoint's posterior is fitted on the validation split twice (velnet.posterior.fit_posterior): with the
sure sign alone (sign_temperature 0, as checkpoints before the mixture) and over every candidate temperature
(what training now does), then scored on --split: per axis RMSE over zero velocity as exp10 scores a global shutter
(up to the six-vector's sign in the labels' units, velnet.posterior.scored_prediction), and the share of frames
blurred by at least --min-blur-px whose rotation points the true one's way (the model's own sign). A third row is
the ceiling of knowing the sign: the sure sign's frame estimate with each frame's sign set by its true rotation,
its axis scales fitted on the validation split the same way. First, with no checkpoint needed, the line `oracle`:
exp10's oracle (the true field's lines and the true depth through the lifted solve), its six-vector turned to
travel forwards as the prior turns a network's: the share whose rotation sign the lines and depth hold.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def rotation_sign(pred: np.ndarray, y: np.ndarray, moving: np.ndarray) -> float:
    """Share of frames `moving` whose predicted rotation (columns 3:) points the true one's way."""
    return float(((pred[:, 3:] * y[:, 3:]).sum(axis=1) > 0)[moving].mean()) if moving.any() else float("nan")


def main(argv: list[str] | None = None) -> int:
    """Fit each checkpoint's posterior both ways on validation, print a row per way and checkpoint."""
    from benchmarks.ego_val import scores
    from velnet import posterior
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split
    from velnet.ego_solve import shrink_axes
    from velnet.inference import batched_forward, exposure_side, prepare

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="*")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test", choices=("val", "test"))
    ap.add_argument("--min-blur-px", type=float, default=3.0)
    args = ap.parse_args(argv)
    from velnet.data import dataset_render_config, read_labels
    from velnet.experiments.exp10_motion_field import EGO, forward_travel, oracle_ego

    labels = read_labels(args.data)
    labels = labels[labels.split == args.split].reset_index(drop=True)
    y, moving = labels[list(EGO)].to_numpy(float), labels.blur_px_max.to_numpy(float) >= args.min_blur_px
    if dataset_render_config(args.data).readout_s == 0:  # a rolling shutter's oracle reads the signed field
        sign = rotation_sign(forward_travel(oracle_ego(args.data, labels, lifted=True)), y, moving)
        print(f"oracle  rotation sign {sign:.3f} ({int(moving.sum())} frames, "
              f"{labels.sequence[moving].nunique()} sequences)", flush=True)
    rows: dict[str, list] = {}
    for ck in args.checkpoints:
        model, cfg = model_from_checkpoint(ck)
        if model.sign_in_frame:
            raise SystemExit(f"{ck}: a signed (rolling-shutter) model has no sign to mix")
        size = (cfg.data.image_height, cfg.data.image_width)
        val, s = (load_split(args.data, part, size, cfg.data.target) for part in ("val", args.split))
        y, moving = s.targets.double().numpy(), s.labels.blur_px_max.to_numpy(float) >= args.min_blur_px
        prepare(model)
        with torch.no_grad():
            dense = batched_forward(model.trunk, s.images, 128)
            dense_val = batched_forward(model.trunk, val.images, 128)
        side, side_val = exposure_side(model, s.exposure_s), exposure_side(model, val.exposure_s)
        mu, p2 = model.target_mean.double().numpy(), model.prior_cov.diagonal().double().numpy()
        answers = {}
        for name, temps in (("sure", (0.0,)), ("mixture", posterior.SIGN_TEMPERATURES)):
            posterior.fit_posterior(model, val, temperatures=temps)
            with torch.no_grad():
                answers[name] = (model.posterior(dense, side)[0].double().numpy(), float(model.sign_temperature))
        # The ceiling: each frame's sure-sign estimate signed by its true rotation, shrunk per axis by scales
        # fitted on validation the same way.
        with torch.no_grad():
            est_val, sd_val = (t.double().numpy() for t in model.frame_estimate(dense_val, side_val, 0.0))
            est, sd = (t.double().numpy() for t in model.frame_estimate(dense, side, 0.0))
        y_val = val.targets.double().numpy()

        def told(e, yy):
            return np.where(((e[:, 3:] * yy[:, 3:]).sum(axis=1) < 0)[:, None], -e, e)

        scales, _ = posterior.axis_scales(told(est_val, y_val), sd_val, y_val, mu, p2)
        known = shrink_axes(torch.from_numpy(told(est, y)), torch.from_numpy(sd), model.target_mean.double(),
                            model.prior_cov.diagonal().double().sqrt(), torch.from_numpy(scales))[0].numpy()
        answers["sign known"] = (known, float("nan"))
        for name, (pred, t) in answers.items():
            ratio, _ = scores(posterior.scored_prediction(model, pred, y), y, moving)
            sign = rotation_sign(pred, y, moving)
            rows.setdefault(name, []).append(np.append(ratio, sign))
            print(f"{ck}  {name:10s} t={t:<8.3g} " + "  ".join(f"{k} {r:.3f}" for k, r in zip(cfg.data.target, ratio))
                  + f"  rotation sign {sign:.3f} ({int(moving.sum())} frames)", flush=True)
    for name, r in rows.items():
        m = np.mean(r, axis=0)
        print(f"mean of {len(r)}  {name:10s} " + "  ".join(f"{v:.3f}" for v in m[:-1]) + f"  sign {m[-1]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
