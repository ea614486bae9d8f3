"""What a study will do, counted from its config before it does it, and a CPU-seconds projection of it.

Counts (frames to render per domain, training and inference images per model run, test frames the
experiments read, and the frames an experiment bounds: its planned_work) are pure functions of the config:
nothing here renders, trains or touches the disk.
CPU-seconds per unit are the reference costs below, measured on one host and scaled by the sitting's
fp32 matmul figure and by the network's arithmetic: a projection that sets expectations and paces the
run's progress bar, not a measurement (`python -m benchmarks.study_cost` measures the unit costs in
the sitting; `velnet run` reports what each stage took).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config import ModelConfig
from ..experiment_config import ExperimentConfig

BASELINE_DOMAINS = ("blurred", "sharp", "dusk", "blurred_c0")  # the test splits exp4 runs the baselines on
# Domains an experiment reads beyond its models' training domains and its own DOMAINS (velnet/experiments/).
READS = {"exp1": ("blurred",), "exp2": ("blur_probe", "blurred_c0"), "exp3": ("places",),
         "exp4": (*BASELINE_DOMAINS, "frame_avg", "drone")}
# An experiment's planned_work unit -> its UnitCosts field.
UNIT_COSTS = {"bound_frames": "bound_frame_cpu_s", "blind_bound_frames": "blind_bound_frame_cpu_s",
              "oracle_draws": "oracle_draw_cpu_s", "blind_reads": "blind_read_cpu_s",
              "ego_bound_frames": "ego_bound_frame_cpu_s", "sign_bound_frames": "sign_bound_frame_cpu_s"}
EVAL_PASSES_AFTER_TRAINING = 3.5  # best.pt on test, OOD features of train and val, MC dropout on val and test


@dataclass(frozen=True)
class UnitCosts:
    """CPU-seconds per unit of work at `matmul_gflops` (fp32 2048² matmul on the host's threads)."""

    matmul_gflops: float
    render_frame_cpu_s: float  # one 64x64 frame (scaled by pixels)
    train_gflop_cpu_s: float  # one GFLOP of a training step (forward + backward, fp32)
    eval_gflop_cpu_s: float  # one GFLOP of inference
    experiment_frame_cpu_s: float  # probes, baselines, features and reports per test frame a domain holds
    worker_start_cpu_s: float = 5.0  # a domain's render workers or a model's process: imports, the texture bank
    # The bounds' units (an experiment's planned_work counts them), a 64x64 frame each (scaled by pixels):
    bound_frame_cpu_s: float = 0.90  # the known-scene bound (`velnet bound`)
    blind_bound_frame_cpu_s: float = 0.65  # the two blind bounds beside it (`--blind`: the patch model's, the grid's)
    oracle_draw_cpu_s: float = 0.038  # one noise draw of the ML oracle (`--oracle-ml`)
    blind_read_cpu_s: float = 0.166  # one ground-grid read (`velnet blur-speed --method whittle`)
    ego_bound_frame_cpu_s: float = 1.9  # the six-axis bound beside the known-scene one (`--ego`)
    sign_bound_frame_cpu_s: float = 18.0  # the rotation's sign beside the six-axis bound (`--ego --sign`)


# Fitted to whole `velnet run experiments/quickstart.toml` runs from empty folders, nothing beside them, on an AMD
# EPYC (AVX2, fp32; 240 x 3 frames, width 0.125, 34 models) at a matmul figure of 181-184 GFLOP/s: in-process
# (study.workers = 1) render 446, train 821, the rest 386 CPU-s; with 2 render workers a domain's render cost
# 5 CPU-s more (docs/benchmarks.md#study-runs). Per-preset render costs differ (a rolling shutter's frame costs
# ~5x a global one's), so a config of other presets projects less well.
# The bounds' units are per-frame measurements scaled to 183 GFLOP/s (docs/benchmarks.md): the known-scene bound
# ~1.3 CPU-s a 64 px frame at ~127 GFLOP/s, the patch model's blind bound ~1 at 111 and the grid's 0.43 a 128 px
# frame at 69 (AVX2); exp11's 64 px oracle (360 frames x 50 draws) about 2,018 - 800 x 1.3 CPU-s at ~127; the
# ground-grid reader 1.2 CPU-s a 128 px read at 101 (2 threads); --ego 8.6 CPU-s a 64 px hand-held frame more than
# the known-scene bound's 4.9 at 41 (2026-12-25: one frame and two); --sign 48 more at 68 (2 frames, nothing beside).
# Numpy's bounds follow the matmul figure only roughly, and a longer blur in pixels takes more exposure samples:
# docs/benchmarks.md compares these with runs.
REFERENCE = UnitCosts(matmul_gflops=183.0, render_frame_cpu_s=0.0202, train_gflop_cpu_s=0.0257,
                      eval_gflop_cpu_s=0.0167, experiment_frame_cpu_s=0.357, worker_start_cpu_s=5.0)


def forward_gflop(model: ModelConfig, height: int, width: int) -> float:
    """GFLOP of one image's forward pass through the study's VGG (convolutions and the three FC layers)."""
    from ..model import VGG16_CFG, scaled_cfg

    layers = VGG16_CFG if model.width == 1.0 else scaled_cfg(model.width)
    c_in, h, w, flop = 3, height, width, 0.0
    for v in layers:
        if v == "M":
            h, w = max(1, h // 2), max(1, w // 2)
        else:
            flop += 2 * 9 * c_in * v * h * w
            c_in = v
    fc = 4096 if model.width == 1.0 else max(64, int(round(4096 * model.width)))
    flop += 2 * (c_in * 49 * fc + fc * fc + fc)
    return flop / 1e9


def split_counts(rc) -> dict[str, int]:
    """Frames per split of a render config (whole sequences per split, as the renderer assigns them)."""
    from data_tools.render import assign_splits

    parts = list(assign_splits(rc).values())
    return {p: parts.count(p) * rc.frames_per_sequence for p in ("train", "val", "test")}


def run_key(tag: str, seed_index: int) -> str:
    """The name of a model tag's seed run: the tag for seed 0, tag_sK after it (the run folder's prefix)."""
    return tag if seed_index == 0 else f"{tag}_s{seed_index}"


@dataclass(frozen=True)
class Work:
    """A study's work in units: frames per rendered domain, (training, inference) images per model run."""

    render_frames: dict[str, int]
    train_images: dict[str, tuple[int, int]]
    experiment_frames: dict[str, int]
    forward_gflop: float
    frame_pixels: int
    render_workers: int = 1
    bound_work: dict[str, dict[str, int]] = field(default_factory=dict)  # experiment -> planned_work's units


def count(cfg: ExperimentConfig, experiments: tuple[str, ...] | None = None) -> Work:
    """The work of a study config's experiments (all of them by default), every domain and model from scratch."""
    from ..experiments import experiment, own_domains, uses_models
    from . import registry

    s = cfg.study
    every = registry.experiment_names(s)
    exps = every if experiments is None else tuple(experiments)
    domains, models = registry.domains_and_models(every)
    registry.checked_skips(s)
    tags = list(dict.fromkeys(t for e in exps for t in uses_models(experiment(e), s)))
    used = {models[t][0] for t in tags}
    for e in exps:  # the domains experiments read directly (test sets, probes)
        used |= (set(own_domains(experiment(e), s)) | set(READS.get(e, ()))) & set(domains)
    render = {d: registry.render_config(domains[d], s).n_frames for d in sorted(used - set(s.dataset_paths()))}
    train = {}
    for t in (t for t in tags if t != "untrained"):
        n = split_counts(registry.render_config(domains[models[t][0]], s))
        over = models[t][2] if len(models[t]) > 2 else None
        epochs = registry.split_overrides(over, cfg.train.epochs)[1].get("epochs", cfg.train.epochs)
        for k in range(registry.seeds_of(t, every, s)):
            steps = epochs * n["train"]
            evals = epochs * n["val"] + n["train"] + EVAL_PASSES_AFTER_TRAINING * (n["val"] + n["test"])
            train[run_key(t, k)] = (steps, int(evals))
    test = split_counts(registry.render_config(domains["blurred"], s))["test"]

    def test_sequences(domain: str) -> int:
        """Sequences in a domain's test split at this study's scale."""
        rc = registry.render_config(domains[domain], s)
        return split_counts(rc)["test"] // rc.frames_per_sequence

    bounds = {e: experiment(e).planned_work(s, test_sequences) for e in exps
              if hasattr(experiment(e), "planned_work")}
    return Work(render, train, {e: test for e in exps}, forward_gflop(cfg.model, s.height, s.width),
                s.height * s.width, s.workers, bounds)


def project(work: Work, gflops: float, costs: UnitCosts = REFERENCE) -> dict[str, float]:
    """Projected CPU-seconds per stage ('render D', 'train TAG', the experiment's name) at a matmul figure."""
    speed = costs.matmul_gflops / max(gflops, 1e-9)  # CPU-seconds scale inversely with the machine's speed
    out = {}
    for d, n in work.render_frames.items():
        start = costs.worker_start_cpu_s if work.render_workers > 1 else 0.0  # in-process: no workers to start
        out[f"render {d}"] = speed * (n * costs.render_frame_cpu_s * work.frame_pixels / 4096 + start)
    for t, (steps, evals) in work.train_images.items():
        out[f"train {t}"] = speed * (work.forward_gflop * (3 * steps * costs.train_gflop_cpu_s
                                                           + evals * costs.eval_gflop_cpu_s) + costs.worker_start_cpu_s)
    for e, n in work.experiment_frames.items():
        out[e] = speed * n * costs.experiment_frame_cpu_s
    for e, units in work.bound_work.items():  # per 64x64 frame: scaled by the frame's pixels
        per_frame = sum(n * getattr(costs, UNIT_COSTS[u]) for u, n in units.items())
        out[e] = out.get(e, 0.0) + speed * per_frame * work.frame_pixels / 4096
    return out
