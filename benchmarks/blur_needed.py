"""How much blur a domain needs before the CNN reads its speed: validation MAE / mean baseline per variant.

    python -m benchmarks.blur_needed [--config experiments/quickstart.toml] [--domain drone]
                                     [--variant NAME:SECTION.KEY=V;SECTION.KEY=V ...]

Trains the domain's velocity model (the study's recipe, its dataset rendered if missing) once per
variant of the study config and prints, from the validation split only, the best validation MAE
over the mean baseline (the training split's mean speed) and the dataset's median `blur_px_max`.
The test split is never read here, so a variant can be chosen without touching what the reports
measure. Default variants: the config as it is, twice its exposure, and twice its resolution; the
last two double the blur in pixels in two ways (a longer shutter, a longer focal length in px).
Models go under `runs/blur_needed/` (trained ones are reused); datasets under the study's data_dir.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from velnet.errors import USER_ERRORS

DEFAULT_VARIANTS = ("as_configured:", "exposure_x2:study.exposure_scale=6.0",
                    "resolution_x2:study.width=128;study.height=128")


def parse_variant(text: str) -> tuple[str, list[str]]:
    """'NAME:a.b=1;c.d=2' -> ('NAME', ['a.b=1', 'c.d=2'])."""
    name, _, sets = text.partition(":")
    if not name:
        raise ValueError(f"--variant '{text}': expected NAME:SECTION.KEY=VALUE;...")
    return name, [s for s in sets.split(";") if s.strip()]


def measure(config: str, domain: str, sets: list[str], progress: bool) -> dict:
    """Train (or reuse) the domain's velocity model under `sets`; validation ratio and median blur."""
    import pandas as pd

    from velnet.experiment_config import load_experiment
    from velnet.study.context import Context

    cfg = load_experiment(config, ["study.name=blur_needed"] + sets)
    study = Context(cfg, progress=progress)
    tag = f"velocity_{domain}"
    if tag not in study.models:
        raise ValueError(f"--domain {domain}: no model '{tag}' (choose from "
                         f"{', '.join(t[9:] for t in study.models if t.startswith('velocity_'))})")
    train, val = study.split(domain, "train"), study.split(domain, "val")
    baseline = float(np.abs(val.targets.numpy() - train.targets.numpy().mean()).mean())
    study.model(tag)
    best = float(json.loads(study.summary_path(tag).read_text())["best_val_mae_mps"])
    labels = pd.read_csv(study.dataset(domain) / "labels.csv")
    rc = study.render_config(domain)
    return {"val_mae_mps": best, "baseline_mps": baseline, "ratio": best / baseline,
            "median_blur_px": float(labels.blur_px_max.median()), "exposure_ms": 1000 * rc.exposure_s,
            "size": f"{rc.width}x{rc.height}"}


def main(argv=None) -> int:
    """Print validation MAE / mean baseline and median blur for each variant."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="experiments/quickstart.toml")
    ap.add_argument("--domain", default="drone")
    ap.add_argument("--variant", action="append", help="NAME:SECTION.KEY=VALUE;... (repeatable)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        variants = [parse_variant(v) for v in (a.variant or DEFAULT_VARIANTS)]
    except ValueError as e:
        ap.error(str(e))
    print(f"blur needed: {a.domain}, {a.config}, validation split only")
    print(f"  {'variant':<16} {'size':>8} {'exposure ms':>12} {'median blur px':>15} {'val MAE m/s':>12} "
          f"{'mean baseline':>14} {'ratio':>6} {'wall s':>7}")
    for name, sets in variants:
        t = time.perf_counter()
        try:
            r = measure(a.config, a.domain, sets, not a.quiet)
        except (ValueError, *USER_ERRORS) as e:  # a bad --set or domain: one line, then the next variant
            print(f"  {name:<16} error: {e}")
            continue
        print(f"  {name:<16} {r['size']:>8} {r['exposure_ms']:12.0f} {r['median_blur_px']:15.2f} "
              f"{r['val_mae_mps']:12.3f} {r['baseline_mps']:14.3f} {r['ratio']:6.2f} {time.perf_counter() - t:7.0f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
