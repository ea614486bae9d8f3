"""A motion-field network's second stage, end to end through its solve, compared on a study's validation split:
the study's trained network (its field and depth formed) fine-tuned with the velocity loss at a weight, against the
same fine-tuning without it (weight 0: as many more epochs of the field and depth losses alone).

    python -m benchmarks.end_to_end experiments/exp10_motion_field_128.toml --velocity-weight 10 [--seed-index 0]
        [--through posterior] [--sign-contrast 1] [--epochs 5] [--lr 1e-4] [--domain mf_handheld]
        [--set train.threads=1 ...]
    python -m benchmarks.end_to_end experiments/exp10_motion_field_128.toml --compare --weights 0,10,10/posterior
        --seeds 2

The first stage is benchmarks.decoder's pyramid network of that seed (the study's network, keyed apart; trained
first if it is missing, as benchmarks.decoder trains it). The second starts from its best.pt (train.init_from) with
a fresh optimiser and a cosine schedule from --lr over --epochs, the field and depth losses kept as its regulariser
(train.velocity_weight; through a global shutter the velocity loss is the lesser of v's and -v's) on the frame's
estimate or, with --through posterior, on the answer shrunk towards the prior (train.velocity_solve), with
--sign-contrast X the sign-contrast loss at weight X (train.sign_contrast_weight: the lines nearer the true field's
than the travel-flipped field's), and its best epoch is chosen by the validation losses it trains, each at its
weight. Each run prints its validation rows as benchmarks.decoder prints them. --compare pairs the trained seeds of
each variant (W, W/posterior, W/contrast=X or W/posterior/contrast=X), and the first stage's, with weight 0 (MSE over
weight 0's, with a 95 % interval over seeds and validation sequences). The validation split, never the test split,
chooses. Run one process a variant, side by side on one thread each.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from benchmarks.decoder import paired_table, print_scores, run_of, validation_answers

EPOCHS, LR = 5, 1e-4  # a tenth of exp10's peak rate: the field has formed, and the velocity loss should refine it


def stage_of(ctx, domain: str, weight: float, seed_index: int, epochs: int = EPOCHS, lr: float = LR,
             through: str = "frame", contrast: float = 0.0):
    """(Config, run folder) of the second stage at velocity weight `weight` (its loss on `through`) and sign-contrast
    weight `contrast` from the first stage of seed_index."""
    base, first = run_of(ctx, domain, "pyramid", seed_index)
    train = replace(base.train, init_from=str(first / "best.pt"), epochs=epochs, lr=lr, warmup_epochs=0,
                    velocity_weight=float(weight), velocity_solve=through, sign_contrast_weight=float(contrast))
    cfg = ctx.store.place(f"mfnet_{domain[3:]}_e2e_{variant_name(weight, through, contrast)}_s{seed_index}",
                          replace(base, train=train))
    return cfg, ctx.store.run_dir(cfg)


def variant_name(weight: float, through: str, contrast: float = 0.0) -> str:
    """A second stage's name: w<weight>, with _posterior where its velocity loss reads the posterior's answer and
    _contrast<X> with a sign-contrast loss."""
    return (f"w{weight:g}" + ("" if through == "frame" else f"_{through}")
            + (f"_contrast{contrast:g}" if contrast else ""))


def parse_variant(spec: str) -> tuple[float, str, float]:
    """(weight, through, contrast) of a --weights item: W, then /posterior and /contrast=X as wanted."""
    weight, *rest = spec.split("/")
    through, contrast = "frame", 0.0
    for part in rest:
        if part.startswith("contrast="):
            contrast = float(part.split("=", 1)[1])
        elif part in ("frame", "posterior"):
            through = part
        else:
            raise SystemExit(f"benchmarks.end_to_end: --weights item '{spec}': W[/posterior][/contrast=X]")
    return float(weight), through, contrast


def compare(ctx, domain: str, variants: list[tuple[float, str, float]], seeds: int, epochs: int, lr: float) -> None:
    """Print each weight's and the first stage's aligned per-axis ratio and MSE over weight 0's, paired."""
    answers: dict[str, list] = {}
    for k in range(seeds):
        runs = {"stage1": run_of(ctx, domain, "pyramid", k)[1]}
        runs.update({variant_name(*v): stage_of(ctx, domain, v[0], k, epochs, lr, v[1], v[2])[1] for v in variants})
        for name, run in runs.items():
            if not (run / "best.pt").is_file():
                raise SystemExit(f"benchmarks.end_to_end: no trained {name} network of seed {k} at {run} (train it "
                                 "first, with the same --set overrides)")
            a, s, cfg = validation_answers(run)
            answers.setdefault(name, []).append(a["aligned"])
    print(f"{domain}: seeds {seeds}; second stage {epochs} epochs from lr {lr:g}")
    paired_table({n: answers[n] for n in ["w0", *[n for n in answers if n != "w0"]]}, "w0", s, cfg.data.target)


def main(argv: list[str] | None = None) -> int:
    """Train (or find) one weight's second stage of a study's set and print its validation scores, or compare."""
    import pandas as pd

    from velnet.experiment_config import load_experiment
    from velnet.study.context import Context
    from velnet.train import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--velocity-weight", type=float, default=10.0)
    ap.add_argument("--domain", default="mf_handheld")
    ap.add_argument("--seed-index", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=EPOCHS)
    ap.add_argument("--lr", type=float, default=LR)
    ap.add_argument("--through", default="frame", choices=("frame", "posterior"),
                    help="what the velocity loss reads (train.velocity_solve)")
    ap.add_argument("--sign-contrast", type=float, default=0.0, help="the sign-contrast loss's weight")
    ap.add_argument("--compare", action="store_true", help="compare the trained seeds of --weights")
    ap.add_argument("--weights", default="0,10", help="with --compare: the variants (W[/posterior][/contrast=X]), 0 among them")
    ap.add_argument("--seeds", type=int, default=1, help="with --compare: seeds 0..N-1")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    ctx = Context(load_experiment(args.config, args.overrides), progress=False)
    if args.compare:
        variants = [parse_variant(v) for v in args.weights.split(",")]
        if (0.0, "frame", 0.0) not in variants:
            raise SystemExit("benchmarks.end_to_end: --weights needs 0, the control every weight is paired with")
        compare(ctx, args.domain, variants, args.seeds, args.epochs, args.lr)
        return 0
    first_cfg, first = run_of(ctx, args.domain, "pyramid", args.seed_index)
    if not (first / "summary.json").is_file():
        train(first_cfg, resume=(first / "last.pt").is_file(), progress=True)
    cfg, run = stage_of(ctx, args.domain, args.velocity_weight, args.seed_index, args.epochs, args.lr, args.through,
                        args.sign_contrast)
    if not (run / "summary.json").is_file():
        train(cfg, resume=(run / "last.pt").is_file(), progress=True)
    epochs = pd.read_csv(run / "metrics.csv")
    print(f"second stage, velocity weight {args.velocity_weight:g} on the {args.through}'s answer, sign contrast "
          f"{args.sign_contrast:g}, seed {args.seed_index}, {args.domain}: {args.epochs} epochs from lr {args.lr:g}, "
          f"training {epochs.epoch_cpu_s.sum():.0f} CPU-s; first stage:")
    print_scores(first)
    print("second stage:")
    print_scores(run)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
