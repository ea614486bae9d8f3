"""A motion-field model's decoder, compared on a study's validation split: the pyramid (1/4 resolution) or the U-Net
(1/2), trained as the study trains its network and scored per axis as exp10 scores it.

    python -m benchmarks.decoder experiments/exp10_motion_field_128.toml --decoder unet [--seed-index 0]
        [--domain mf_handheld] [--set study.workers=1 ...]
    python -m benchmarks.decoder experiments/exp10_motion_field_128.toml --compare --seeds 2
    python -m benchmarks.decoder experiments/exp10_motion_field_128.toml --compare --seeds 2 \
        --with train.sign_contrast_weight=10

Renders the study's set through its own cache (the same frames its run reads), trains the study's network for that
set and seed with model.decoder set (into the study's models folder, keyed apart; resumed where it stopped), and
prints per axis RMSE / zero-velocity RMSE on the validation split: `aligned` as exp10 scores it (through a global
shutter each frame's six-vector or its negative, the nearer), `own` with the model's own sign, `frame` the frame's
estimate before the prior; then the six-vector's and the rotation's sign on frames of 3 px or more and the run's
training CPU-seconds. Run one process a decoder, side by side on one thread each (--set train.threads=1).
--compare reads the trained seeds of both decoders and prints, per axis, each decoder's aligned ratio and the U-Net's
mean squared error over the pyramid's, paired on the same seeds and frames, with a 95 % interval over seeds and
validation sequences (velnet.stats.hierarchical_bootstrap). With --with KEY=VALUE (repeatable) it compares one
decoder's networks (--decoder) trained with those settings too (`with`, keyed apart: train it with --set KEY=VALUE)
against the same decoder's without them. The validation split, never the test split, chooses.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DECODERS = ("pyramid", "unet")
MIN_BLUR_PX = 3.0  # the sign is counted on frames blurred this much or more (exp10's SIGN_BLUR_PX)


def run_of(ctx, domain: str, decoder: str, seed_index: int):
    """(Config, run folder) of the study's network for a set and seed with `decoder`, keyed apart from the study's."""
    from dataclasses import replace

    tag = f"mfnet_{domain[3:]}"
    base = ctx.train_config(tag, seed_index)
    cfg = ctx.store.place(f"{tag}_{decoder}_s{seed_index}", replace(base, model=replace(base.model, decoder=decoder)))
    return cfg, ctx.store.run_dir(cfg)


def validation_answers(run: Path) -> tuple[dict[str, np.ndarray], object, object]:
    """({aligned, own, frame}: (N, 6) answers in target units, the validation Split, the model's Config) of a run."""
    from benchmarks.ego_val import answers
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split
    from velnet.posterior import scored_prediction

    model, cfg = model_from_checkpoint(run / "best.pt")
    s = load_split(cfg.data.path, "val", (cfg.data.image_height, cfg.data.image_width), cfg.data.target)
    got = answers(model, s)
    own, frame = got["answer"], got["frame"]
    y = s.targets.double().numpy()
    return {"aligned": scored_prediction(model, own, y), "own": own, "frame": frame}, s, cfg


def sign_shares(pred: np.ndarray, y: np.ndarray, moving: np.ndarray) -> tuple[float, float]:
    """(the six-vector's, the rotation's) share of frames `moving` whose answer points the true one's way."""
    if not moving.any():
        return float("nan"), float("nan")
    return (float(((pred * y).sum(axis=1) > 0)[moving].mean()),
            float(((pred[:, 3:] * y[:, 3:]).sum(axis=1) > 0)[moving].mean()))


def compare(variants: dict[str, tuple], domain: str, seeds: int, base: str) -> None:
    """Print each variant's (name: (study Context, decoder)) aligned per-axis ratio over its seeds and each other's
    MSE over base's, paired on seeds and frames."""
    answers: dict[str, list] = {name: [] for name in variants}
    for name, (ctx, d) in variants.items():
        for k in range(seeds):
            _, run = run_of(ctx, domain, d, k)
            if not (run / "best.pt").is_file():
                raise SystemExit(f"benchmarks.decoder: no trained {name} network of seed {k} at {run} (train it "
                                 "first, with the same --set overrides)")
            a, s, cfg = validation_answers(run)
            answers[name].append(a["aligned"])
    print(f"{domain}: seeds a variant: {seeds}")
    paired_table(answers, base, s, cfg.data.target)


def paired_table(answers: dict[str, list[np.ndarray]], base: str, s, targets: tuple[str, ...]) -> None:
    """Print per axis each variant's aligned RMSE / zero-velocity RMSE over its seeds' answers (each (N, 6) on the
    validation Split s) and each other variant's MSE over base's, paired on seeds and frames, with a 95 % interval
    over seeds and validation sequences (velnet.stats.hierarchical_bootstrap); then each variant's signs."""
    from velnet.stats import hierarchical_bootstrap

    y = s.targets.double().numpy()
    seq = s.labels.sequence.to_numpy()
    moving = s.labels.blur_px_max.to_numpy(float) >= MIN_BLUR_PX
    err = {d: (np.stack(a) - y) ** 2 for d, a in answers.items()}  # (seeds, N, 6)
    seeds = len(answers[base])
    zero = (y ** 2).mean(axis=0)
    others = [d for d in answers if d != base]
    print(f"{len(y)} validation frames of {len(np.unique(seq))} sequences; aligned RMSE / zero-velocity RMSE, and "
          f"MSE over {base}'s (95 % over seeds and sequences)")
    for j, t in enumerate(targets):
        cols = [f"{d} {np.sqrt(err[d][:, :, j].mean() / zero[j]):.3f}" for d in answers]
        for d in others:
            eo, eb = err[d][..., j], err[base][..., j]  # (seeds, N)
            est, lo, hi = hierarchical_bootstrap(
                lambda si, fi, eo=eo, eb=eb: eo[np.ix_(si, fi)].mean() / eb[np.ix_(si, fi)].mean(), seeds, seq)
            cols.append(f"{d}/{base} MSE {est:.3f} ({lo:.3f}-{hi:.3f})")
        print(f"  {t:7s} " + "  ".join(cols))
    for d, a in answers.items():
        shares = np.array([sign_shares(p, y, moving) for p in a])
        print(f"  {d}: six-vector sign {shares[:, 0].mean():.3f}, rotation sign {shares[:, 1].mean():.3f} "
              f"(mean over seeds, {int(moving.sum())} frames of {MIN_BLUR_PX:g} px or more)")


def main(argv: list[str] | None = None) -> int:
    """Train (or find) one decoder's network of a study's set and print its validation scores, or compare both."""
    import pandas as pd

    from velnet.experiment_config import load_experiment
    from velnet.study.context import Context
    from velnet.train import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--decoder", default="pyramid", choices=DECODERS)
    ap.add_argument("--domain", default="mf_handheld")
    ap.add_argument("--seed-index", type=int, default=0)
    ap.add_argument("--compare", action="store_true", help="compare both decoders' trained seeds")
    ap.add_argument("--seeds", type=int, default=1, help="with --compare: seeds 0..N-1 of each decoder")
    ap.add_argument("--with", dest="extra", action="append", default=[], metavar="KEY=VALUE",
                    help="with --compare: the --decoder networks trained with these settings against those without")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    ctx = Context(load_experiment(args.config, args.overrides), progress=False)
    if args.compare:
        if args.extra:
            print(f"with: {' '.join(args.extra)}")
            other = Context(load_experiment(args.config, args.overrides + args.extra), progress=False)
            compare({args.decoder: (ctx, args.decoder), "with": (other, args.decoder)}, args.domain, args.seeds,
                    args.decoder)
        else:
            compare({d: (ctx, d) for d in DECODERS}, args.domain, args.seeds, "pyramid")
        return 0
    cfg, run = run_of(ctx, args.domain, args.decoder, args.seed_index)
    if not (run / "summary.json").is_file():
        train(cfg, resume=(run / "last.pt").is_file(), progress=True)
    epochs = pd.read_csv(run / "metrics.csv")
    print(f"decoder {args.decoder}, seed {args.seed_index}, {args.domain}: dense stride {cfg.model.dense_stride}, "
          f"training {epochs.epoch_cpu_s.sum():.0f} CPU-s over {len(epochs)} epochs")
    print_scores(run)
    return 0


def print_scores(run: Path) -> None:
    """Print a run's validation rows (aligned, own, frame): per axis RMSE / zero-velocity RMSE and the signs."""
    from benchmarks.ego_val import scores

    rows, s, cfg = validation_answers(run)
    y = s.targets.double().numpy()
    moving = s.labels.blur_px_max.to_numpy(float) >= MIN_BLUR_PX
    print(f"  {len(y)} validation frames ({int(moving.sum())} of {MIN_BLUR_PX:g} px or more)")
    for name, pred in rows.items():
        ratio, _ = scores(pred, y, moving)
        sign, rot_sign = sign_shares(pred, y, moving)
        print(f"  {name:7s} " + "  ".join(f"{t} {r:.3f}" for t, r in zip(cfg.data.target, ratio))
              + f"  sign {sign:.3f}  rotation sign {rot_sign:.3f}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
