"""A motion-field model's decoder, compared on a study's validation split: the pyramid (1/4 resolution) or the U-Net
(1/2), trained as the study trains its network and scored per axis as exp10 scores it.

    python -m benchmarks.decoder experiments/exp10_motion_field_128.toml --decoder unet [--seed-index 0]
        [--domain mf_handheld] [--set study.workers=1 ...]

Renders the study's set through its own cache (the same frames its run reads), trains the study's network for that
set and seed with model.decoder set (into the study's models folder, keyed apart; resumed where it stopped), and
prints per axis RMSE / zero-velocity RMSE on the validation split: `aligned` as exp10 scores it (through a global
shutter each frame's six-vector or its negative, the nearer), `own` with the model's own sign, `frame` the frame's
estimate before the prior; then the rotation's sign on frames of 3 px or more and the run's training CPU-seconds.
Run one process a decoder, side by side on one thread each (--set train.threads=1), and compare their lines: the
validation split, never the test split, chooses the decoder.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def main(argv: list[str] | None = None) -> int:
    """Train (or find) one decoder's network of a study's set and print its validation scores."""
    from dataclasses import replace

    import pandas as pd

    from benchmarks.ego_val import scores
    from velnet.checkpoint import model_from_checkpoint
    from velnet.config import load_experiment
    from velnet.data import load_split
    from velnet.inference import batched_forward, exposure_side, predict_batches, prepare
    from velnet.posterior import scored_prediction
    from velnet.study.context import Context
    from velnet.train import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--decoder", default="pyramid", choices=("pyramid", "unet"))
    ap.add_argument("--domain", default="mf_handheld")
    ap.add_argument("--seed-index", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    ctx = Context(load_experiment(args.config, args.overrides), progress=False)
    tag = f"mfnet_{args.domain[3:]}"
    base = ctx.train_config(tag, args.seed_index)
    cfg = ctx.store.place(f"{tag}_{args.decoder}_s{args.seed_index}",
                          replace(base, model=replace(base.model, decoder=args.decoder)))
    run = ctx.store.run_dir(cfg)
    if not (run / "summary.json").is_file():
        train(cfg, resume=(run / "last.pt").is_file(), progress=True)
    model, _ = model_from_checkpoint(run / "best.pt")
    s = load_split(cfg.data.path, "val", (cfg.data.image_height, cfg.data.image_width), cfg.data.target)
    y = s.targets.double().numpy()
    moving = s.labels.blur_px_max.to_numpy(float) >= 3.0
    own = np.asarray(predict_batches(model, s.images, 64, exposure_s=s.exposure_s), np.float64)
    with torch.no_grad():
        prepare(model)
        dense = batched_forward(model.trunk, s.images, 64)
        frame = model.frame_estimate(dense, exposure_side(model, s.exposure_s))[0].double().numpy()
    rows = {"aligned": scored_prediction(model, own, y), "own": own, "frame": frame}
    epochs = pd.read_csv(run / "metrics.csv")
    print(f"decoder {args.decoder}, seed {args.seed_index}, {args.domain}: {len(y)} validation frames "
          f"({int(moving.sum())} of 3 px or more), dense stride {cfg.model.dense_stride}, "
          f"{sum(p.numel() for p in model.parameters())} parameters, training {epochs.epoch_cpu_s.sum():.0f} CPU-s "
          f"over {len(epochs)} epochs")
    for name, pred in rows.items():
        ratio, sign = scores(pred, y, moving)
        rot_sign = float(((pred[:, 3:] * y[:, 3:]).sum(axis=1) > 0)[moving].mean()) if moving.any() else np.nan
        print(f"  {name:7s} " + "  ".join(f"{t} {r:.3f}" for t, r in zip(cfg.data.target, ratio))
              + f"  sign {sign:.3f}  rotation sign {rot_sign:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
