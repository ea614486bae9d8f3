"""`velnet run`: a study's experiments end to end, cached and resumable.

The run loop only: train what the pending experiments declare (velnet.study.schedule), run each
experiment on the study's context (velnet.study.context), write its results with their provenance,
then the reports (velnet.study.report) and where the time went.
"""

from __future__ import annotations

from pathlib import Path

import torch

from data_tools.config import to_dict
from data_tools.files import output_lock

from ..experiment_config import ExperimentConfig
from ..experiments import experiment, uses_models
from . import plan
from .context import Context
from .plan import run_key
from .progress import RunBar
from .report import write_reports
from .revision import git_changes, git_revision
from .schedule import train_side_by_side
from .timing import cpu_ticks, matmul_peak_gflops, steal_share


def prepare_models(ctx: Context, experiments: list[str]) -> None:
    """Render the datasets of, and train, every model the experiments use that has no finished run.

    With study.train_jobs > 1 on a CPU the models train side by side (velnet.study.schedule); otherwise
    each model is trained on first use, in this process.
    """
    tags = list(dict.fromkeys(t for e in experiments for t in uses_models(experiment(e), ctx.s)))
    todo = [(t, k) for t, k in ctx.model_runs(tags) if not ctx.summary_path(t, k).is_file()]
    jobs = min(ctx.s.train_jobs, len(todo))
    if jobs <= 1 or torch.cuda.is_available():
        return
    cfgs = [ctx.train_config(t, k) for t, k in todo]  # renders any missing dataset first
    keys = {c.train.name: f"train {run_key(t, k)}" for c, (t, k) in zip(cfgs, todo)}
    ctx.bar.stage(f"train {len(todo)} models, {jobs} side by side")
    with ctx.timed(f"train ({jobs} jobs, {len(todo)} models)"):
        train_side_by_side(cfgs, jobs, progress=ctx.inner_progress, on_done=lambda name: ctx.bar.done(keys[name]))
    ctx.built["trained"].extend(c.train.name for c in cfgs)


def run_experiment(ctx: Context, exp: str) -> None:
    """Run one experiment on the context and write its results JSON with provenance."""
    ctx.bar.stage(exp)
    with ctx.timed(f"{exp} (probes, metrics)"):
        ctx.running = exp
        try:
            result = experiment(exp).run(ctx)
        finally:
            ctx.running = None
    result["meta"] = {"experiment": exp, "study": to_dict(ctx.s), "config": to_dict(ctx.cfg),
                      "git_revision": git_revision(), "git_changes": git_changes(),
                      "datasets": {d: str(ctx.dataset(d)) for d in ctx.used_domains()}}
    ctx.store.write_result(exp, result)
    ctx.bar.done(exp)


def pending_projection(ctx: Context, pending: list[str], gflops: float) -> dict[str, float]:
    """Projected CPU-seconds of what is left to do: unrendered domains, untrained runs, pending experiments."""
    work = plan.count(ctx.cfg, tuple(pending))
    out = plan.project(work, gflops)
    for d in work.render_frames:
        if (ctx.dataset_path(d) / "manifest.json").is_file():
            out.pop(f"render {d}")
    for t, k in ctx.model_runs(dict.fromkeys(t for e in pending for t in uses_models(experiment(e), ctx.s))):
        if t != "untrained" and ctx.summary_path(t, k).is_file():
            out.pop(f"train {run_key(t, k)}", None)
    return out


def projection_line(name: str, projected: dict[str, float], gflops: float, threads: int) -> str:
    """What the run will take, by the plan: CPU-seconds per kind of stage and the wall time on these threads."""
    kinds = {"render": 0.0, "train": 0.0, "experiments": 0.0}
    for k, v in projected.items():
        kinds[k.split(" ")[0] if k.split(" ")[0] in kinds else "experiments"] += v
    total = sum(kinds.values())
    wall_min = total / max(threads, 1) / 60
    return (f"[{name}] projected {total:,.0f} CPU-s (render {kinds['render']:,.0f}, train {kinds['train']:,.0f}, "
            f"experiments {kinds['experiments']:,.0f}): about {wall_min:.0f} min on {threads} threads at this sitting's "
            f"{gflops:.0f} GFLOP/s (velnet.study.plan)" if wall_min >= 1 else f"[{name}] projected {total:,.0f} CPU-s: "
            "under a minute")


def run_study(cfg: ExperimentConfig, progress: bool = True) -> tuple[dict, list[str]]:
    """Run every listed experiment whose results are missing, then the reports; returns what was built and timings."""
    ctx = Context(cfg, progress)
    with output_lock(ctx.store.root, wait=False):  # two runs of one study would train the same models twice
        return _run_locked(ctx)


def cpu_model(path: str = "/proc/cpuinfo") -> str:
    """The CPU's model name (/proc/cpuinfo's first 'model name'; the platform's word for it elsewhere)."""
    import platform

    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_description(precision: str) -> dict:
    """Where a run is made: CPU model and whether it does bf16 in hardware, torch version, the precision the
    models train at there, threads. Single-seed numbers made in bf16 on one host and fp32 on another differ by
    about their intervals, so every report names these (runs/<study>/host.json)."""
    from ..inference import native_bf16, resolve_precision

    cpu = torch.device("cpu")
    return {"cpu": cpu_model(), "bf16_native": bool(native_bf16(cpu)), "torch": torch.__version__,
            "precision": resolve_precision(precision, cpu), "threads": torch.get_num_threads()}


def host_reading() -> dict:
    """This sitting's machine speed (fp32 2048² matmul GFLOP/s on torch's threads) and the host's CPU ticks."""
    return {"matmul_fp32_gflops": matmul_peak_gflops("fp32"), "threads": torch.get_num_threads(), "ticks": cpu_ticks()}


def _run_locked(ctx: Context) -> tuple[dict, list[str]]:
    """run_study's work, with the study folder's lock held."""
    cfg = ctx.cfg
    start = host_reading()  # budgets are CPU-seconds at a stated machine speed: measured at both ends
    ctx.store.write("host.json", {**machine_description(cfg.train.precision),
                                  "matmul_fp32_gflops": round(start["matmul_fp32_gflops"])})
    pending = [e for e in ctx.experiments if not ctx.store.result_is_current(e)]
    projected = pending_projection(ctx, pending, start["matmul_fp32_gflops"])
    if ctx.progress:
        print(f"[{ctx.s.name}] fp32 matmul {start['matmul_fp32_gflops']:.0f} GFLOP/s on {start['threads']} threads",
              flush=True)
        print(projection_line(ctx.s.name, projected, start["matmul_fp32_gflops"], start["threads"]), flush=True)
    ctx.bar = RunBar(projected, enabled=ctx.progress)
    try:
        prepare_models(ctx, pending)
        for exp in pending:
            run_experiment(ctx, exp)
    except BaseException:
        ctx.bar.close(fill=False)  # a failed run's bar stays where it stopped
        raise
    ctx.bar.close()
    ctx.store.write("results/calibration.json", {"intervals": ctx.calibration_rows()})
    ctx.store.write("config.json", to_dict(cfg))
    with ctx.timed("reports"):
        write_reports(ctx.store.root, Path(ctx.s.reports_dir))
    end = host_reading()
    host = {"matmul_fp32_gflops_start": start["matmul_fp32_gflops"], "matmul_fp32_gflops_end": end["matmul_fp32_gflops"],
            "threads": start["threads"], "steal_share": steal_share(start["ticks"], end["ticks"])}
    ctx.store.write("timings.json", {**ctx.timed.as_json(), "host": host})
    return ctx.built, [*ctx.timed.lines(), f"host: fp32 matmul {host['matmul_fp32_gflops_start']:.0f} GFLOP/s at the "
                       f"start, {host['matmul_fp32_gflops_end']:.0f} at the end ({host['threads']} threads); steal "
                       f"{100 * host['steal_share']:.1f} % of the host's CPU time over the run"]
