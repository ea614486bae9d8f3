"""`velnet bound`: the Cramér–Rao bound on speed from blur of a rendered dataset's frames, and the oracle's reach.

Each frame is re-rendered from its dataset's manifest (config and seed) without noise at neighbouring blur speeds
(data_tools.bound); the table has one row a frame. An imported real dataset has no scene to re-render: refused.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .errors import VelnetError

COLUMNS = ("image", "speed_mps", "blur_speed_mps", "blur_px_max", "exposure_s", "fisher", "crb_mps", "crb_rel",
           "n_samples", "noise_model", "reason")
ML_COLUMNS = ("ml_rmse_mps", "ml_bias_mps", "efficiency")
BLIND_COLUMNS = ("crb_blind_mps", "crb_blind_rel", "crb_grid_mps", "crb_grid_rel")
EGO_COLUMNS = ("crb_vx_mps", "crb_vy_mps", "crb_vz_mps", "crb_wx_dps", "crb_wy_dps", "crb_wz_dps")
SIGN_COLUMNS = ("sign_sep", "sign_ideal")  # the rotation's sign: its mirror's distance (noise sd), Phi(d / 2)
MAX_DRAWS = 10_000  # noise draws a frame for the oracle (the study's study.bound_draws cap)
ORACLE_MIN_DRAWS = 2  # an RMSE needs two draws


def checked_rows(labels, cfg, root) -> None:
    """VelnetError naming the first label row a bound cannot stand on: the columns it reads missing or not numbers,
    a sequence or frame the manifest's render does not have, a speed that is not finite in [0, MAX_SPEED_MPS]."""
    import pandas as pd

    from data_tools.limits import MAX_SPEED_MPS

    path = f"{root}/labels.csv"
    for col in ("sequence", "frame", "speed_mps", "blur_px_max"):
        if col not in labels.columns:
            raise VelnetError(f"{path} has no '{col}' column (a bound reads it)")
        if not pd.api.types.is_numeric_dtype(labels[col]):
            raise VelnetError(f"{path}: column '{col}' is not all numbers")
    limits = {"sequence": cfg.n_sequences, "frame": cfg.frames_per_sequence}
    for col, n in limits.items():
        v = labels[col].to_numpy(float)
        bad = ~np.isfinite(v) | (v != np.round(v)) | (v < 0) | (v >= n)
        if bad.any():
            k = int(np.argmax(bad))
            raise VelnetError(f"{path}:{k + 2}: {col} {labels[col].iloc[k]} is not one of the render's {n} "
                              f"({col} 0-{n - 1} in its manifest)")
    for col, hi in (("speed_mps", MAX_SPEED_MPS), ("blur_px_max", math.inf)):
        v = labels[col].to_numpy(float)
        bad = ~np.isfinite(v) | (v < 0) | (v > hi)
        if bad.any():
            k = int(np.argmax(bad))
            raise VelnetError(f"{path}:{k + 2}: {col} must be a finite number in [0, {hi:g}], got {labels[col].iloc[k]}")


def pick_frames(labels, split: str | None, n: int | None):
    """Rows of `split` (all where None), n of them spread evenly over the sorted frames (all where n is None)."""
    df = labels if split is None else labels[labels.split == split]
    df = df.sort_values(["sequence", "frame"]).reset_index(drop=True)
    if df.empty:
        raise VelnetError(f"no frames in split '{split}'")
    if n is not None and n < len(df):
        df = df.iloc[np.unique(np.linspace(0, len(df) - 1, n).round().astype(int))].reset_index(drop=True)
    return df


def bound_table(root: str | os.PathLike, split: str | None = "test", n_frames: int | None = None,
                draws: int = 0, progress: bool = True, images: list[str] | None = None,
                oracle_images: set[str] | None = None, ego: bool = False, workers: int = 1, blind: bool = False,
                sign: bool = False):
    """One row a frame (COLUMNS, and ML_COLUMNS with draws > 0); deterministic: draws from (seed, sequence, frame).

    images: bound only these frames (by their `image` path), in that order; oracle_images: the oracle reads only
    these (None: every frame, where draws > 0). ego: also the per-axis bounds of the six ego-velocities from the
    6x6 Fisher matrix (EGO_COLUMNS; data_tools.ego_bound.ego_fisher). sign (with ego): also the rotation's sign, the
    distance of the nearest render with it reversed and the ideal test's accuracy (SIGN_COLUMNS; data_tools.ego_bound.
    sign_separation: an upper bound on a reader's sign accuracy). workers: processes sharing the frames out by
    sequence (the table is the same whatever their number: each frame depends only on itself). blind: also the
    bounds with the texture unknown (BLIND_COLUMNS): the patch model's over the whole ground, from the noise-free
    frame (crb_blind_*; data_tools.whittle.blind_information), and the ground-grid model's, the likelihood the
    ground-grid reader maximises, at the true blur speed with its nuisance fitted on the dataset's own image
    (crb_grid_*; data_tools.ground_grid.grid_bound_mps; empty under 64 px high, the least it reads).
    """
    import pandas as pd
    from tqdm import tqdm

    from data_tools.limits import spawn_pool, worker_count
    from data_tools.render import one_thread_worker

    from .data import dataset_render_config, read_labels

    cfg = dataset_render_config(root)
    if n_frames is not None and n_frames < 1:
        raise VelnetError(f"--frames must be at least 1, got {n_frames}")
    if draws != 0 and not ORACLE_MIN_DRAWS <= draws <= MAX_DRAWS:
        raise VelnetError(f"--draws must be in {ORACLE_MIN_DRAWS}-{MAX_DRAWS} for the oracle (0: none), got {draws}")
    if workers < 1:
        raise VelnetError(f"--workers must be at least 1, got {workers}")
    if sign and not ego:
        raise VelnetError("--sign needs --ego (the sign's fit runs on the six-axis model's sampling)")
    labels = read_labels(root)
    checked_rows(labels, cfg, root)
    df = pick_frames(labels, split, n_frames)
    if images is not None:
        df = df.set_index("image").loc[list(images)].reset_index()
    tasks = [(cfg, str(root), lab.image, int(lab.sequence), int(lab.frame), float(lab.speed_mps), float(lab.blur_px_max), draws,
              draws > 0 and (oracle_images is None or lab.image in oracle_images), ego, blind, sign)
             for lab in df.itertuples()]
    rows = []
    # Closed on any exit (an interrupt too), so no bar is redrawn after velnet's own last line.
    with tqdm(total=len(tasks), desc="bound", unit="frame", disable=not progress) as bar:
        if worker_count(workers, len(tasks)) == 1:
            for t in tasks:
                rows.append(_frame_row(t))
                bar.update()
        else:
            with spawn_pool(worker_count(workers, len(tasks)), initializer=one_thread_worker) as pool:
                for row in pool.imap(_frame_row, tasks):
                    rows.append(row)
                    bar.update()
    out = pd.DataFrame(rows, columns=list(COLUMNS) + (list(ML_COLUMNS) if draws else [])
                       + (list(EGO_COLUMNS) if ego else []) + (list(SIGN_COLUMNS) if sign else [])
                       + (list(BLIND_COLUMNS) if blind else []))
    # An infinite bound is an empty cell with its reason, never a bare inf.
    return out.replace([np.inf, -np.inf], np.nan)


_CONTEXT: dict = {}  # a worker's sequence context: frames arrive grouped by sequence


def _frame_row(task: tuple) -> dict:
    """One frame's row of the bound table (a task of bound_table, in this process or a worker)."""
    from data_tools.bound import FrameModel, frame_bound, oracle_ml
    from data_tools.ego_bound import ego_fisher, ideal_sign_accuracy, sign_separation
    from data_tools.render import sequence_context

    cfg, root, image, seq, frame, speed_mps, blur_px_max, draws, oracle, ego, blind, sign = task
    if _CONTEXT.get("key") != (cfg, seq):
        _CONTEXT.update(key=(cfg, seq), ctx=sequence_context(cfg, seq))
    model = FrameModel(cfg, _CONTEXT["ctx"], frame)
    b = frame_bound(model)
    row = {"image": image, "speed_mps": speed_mps, "blur_speed_mps": b.blur_speed_mps, "blur_px_max": blur_px_max,
           "exposure_s": model.exposure_s, "fisher": b.fisher, "crb_mps": b.crb_mps, "crb_rel": b.crb_rel,
           "n_samples": b.n_samples, "noise_model": b.noise_model, "reason": b.reason}
    if draws:
        row.update(dict.fromkeys(ML_COLUMNS, math.nan))
        if oracle and math.isfinite(b.crb_mps):
            est = oracle_ml(model, b, draws, np.random.default_rng([cfg.seed, seq, frame, 11]))
            rmse = float(np.sqrt(np.mean((est - b.blur_speed_mps) ** 2)))
            row.update(ml_rmse_mps=rmse, ml_bias_mps=float(est.mean() - b.blur_speed_mps), efficiency=rmse / b.crb_mps)
    if ego:
        crb6 = ego_fisher(model)[1] if model.exposure_s > 0 else np.full(6, np.inf)
        row.update(dict(zip(EGO_COLUMNS, map(float, crb6))))
    if sign:
        d = sign_separation(model)[0] if model.exposure_s > 0 else 0.0  # after ego_fisher: its sampling
        row.update(sign_sep=d, sign_ideal=ideal_sign_accuracy(d))
    if blind:
        row.update(_blind_row(model, b))
        row.update(_grid_row(model, b, os.path.join(root, image), cfg.tone))
    return row


def _blind_row(model, b) -> dict:
    """BLIND_COLUMNS of one frame: the Whittle bound of its ground with the texture unknown, read from the
    noise-free frame its known-scene bound b rendered (inf where the frame holds no blur)."""
    from data_tools.whittle import blind_information

    v, m, info = b.blur_speed_mps, b.measurement, 0.0
    if m is not None and v > 0:
        info = blind_information(model.cam.with_exposure(model.exposure_s), m.mean_dn, m.var_dn2, v)
    crb = 1.0 / math.sqrt(info) if info > 0 else math.inf
    return {"crb_blind_mps": crb, "crb_blind_rel": crb / v if v > 0 else math.inf}


def _grid_row(model, b, path: str, tone: str) -> dict:
    """The crb_grid_* columns of one frame: the ground-grid model's bound at the frame's true blur speed, read from
    its image file at path (NaN under MIN_HEIGHT_PX high; inf where the frame holds no blur)."""
    from PIL import Image

    from data_tools.ground_grid import MIN_HEIGHT_PX, grid_bound_mps

    rgb = np.asarray(Image.open(path).convert("RGB"))
    v = b.blur_speed_mps
    if rgb.shape[0] < MIN_HEIGHT_PX:
        return {"crb_grid_mps": math.nan, "crb_grid_rel": math.nan}
    crb = grid_bound_mps(rgb, model.cam.with_exposure(model.exposure_s), tone, v)  # inf where v is not > 0
    return {"crb_grid_mps": crb, "crb_grid_rel": crb / v if v > 0 else math.inf}


def summary(table) -> str:
    """Two lines: frames, median relative bound (where finite), and the oracle's efficiency where it ran."""
    finite = table.crb_rel.notna()
    text = (f"{len(table)} frames, {int(finite.sum())} with a finite bound; median CRB "
            f"{100 * table.crb_rel[finite].median():.2f} % of the blur speed" if finite.any()
            else f"{len(table)} frames, none with a finite bound ({table.reason.iloc[0]})")
    for col, name in (("crb_blind_rel", "blind (patch model)"), ("crb_grid_rel", "blind (ground-grid model)")):
        if col in table and table[col].notna().any():
            text += f"\nmedian {name} bound {100 * table[col].median():.2f} % over {int(table[col].notna().sum())} frames"
    if "efficiency" in table and table.efficiency.notna().any():
        blurred = table[table.efficiency.notna() & (table.blur_px_max >= 2)]
        if len(blurred):
            e = blurred.efficiency
            text += (f"\noracle ML / CRB over {len(blurred)} frames of >= 2 px blur: median {e.median():.3f}, "
                     f"range {e.min():.3f}-{e.max():.3f}")
    return text
