"""`velnet run`: a study's experiments end to end, cached and resumable.

The run loop only: train what the pending experiments declare (velnet.study.schedule), run each
experiment on the study's context (velnet.study.context), write its results with their provenance,
then the reports (velnet.study.report) and where the time went.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

from data_tools.config import to_dict
from data_tools.files import output_lock

from ..config import ExperimentConfig
from ..experiments import experiment
from .context import Context
from .report import write_reports
from .schedule import train_side_by_side


def git_revision() -> str:
    """The current git commit (with +dirty when the tree has changes), or 'unknown'."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=Path(__file__).parent, timeout=10).stdout.strip()
        return (rev + ("+dirty" if dirty else "")) or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def prepare_models(ctx: Context, experiments: list[str]) -> None:
    """Render the datasets of, and train, every model the experiments use that has no finished run.

    With study.train_jobs > 1 on a CPU the models train side by side (velnet.study.schedule); otherwise
    each model is trained on first use, in this process.
    """
    tags = list(dict.fromkeys(t for e in experiments for t in experiment(e).USES_MODELS))
    todo = [t for t in tags if not ctx.summary_path(t).is_file()]
    jobs = min(ctx.s.train_jobs, len(todo))
    if jobs <= 1 or torch.cuda.is_available():
        return
    cfgs = [ctx.train_config(t) for t in todo]  # renders any missing dataset first
    with ctx.timed(f"train ({jobs} jobs, {len(todo)} models)"):
        train_side_by_side(cfgs, jobs, progress=ctx.progress)
    ctx.built["trained"].extend(todo)


def run_experiment(ctx: Context, exp: str) -> None:
    """Run one experiment on the context and write its results JSON with provenance."""
    if ctx.progress:
        print(f"[{ctx.s.name}] {exp}", flush=True)
    with ctx.timed(f"{exp} (probes, metrics)"):
        ctx.running = exp
        try:
            result = experiment(exp).run(ctx)
        finally:
            ctx.running = None
    result["meta"] = {"experiment": exp, "study": to_dict(ctx.s), "config": to_dict(ctx.cfg),
                      "git_revision": git_revision(),
                      "datasets": {d: str(ctx.dataset(d)) for d in ctx.used_domains()}}
    ctx.store.write_result(exp, result)


def run_study(cfg: ExperimentConfig, progress: bool = True) -> tuple[dict, list[str]]:
    """Run every listed experiment whose results are missing, then the reports; returns what was built and timings."""
    ctx = Context(cfg, progress)
    with output_lock(ctx.store.root, wait=False):  # two runs of one study would train the same models twice
        return _run_locked(ctx)


def _run_locked(ctx: Context) -> tuple[dict, list[str]]:
    """run_study's work, with the study folder's lock held."""
    cfg = ctx.cfg
    pending = [e for e in ctx.experiments if not ctx.store.result_is_current(e)]
    prepare_models(ctx, pending)
    for exp in pending:
        run_experiment(ctx, exp)
    ctx.store.write("results/calibration.json", {"intervals": ctx.calibration_rows()})
    ctx.store.write("config.json", to_dict(cfg))
    with ctx.timed("reports"):
        write_reports(ctx.store.root, Path(ctx.s.reports_dir))
    ctx.store.write("timings.json", ctx.timed.as_json())
    return ctx.built, ctx.timed.lines()
