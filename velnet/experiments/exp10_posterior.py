"""exp10's posterior: the test coverage of the motion-field network's intervals, how often each axis was observable,
and what each model's posterior fitted on its validation split (velnet.posterior.fit_posterior)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..calibration import intervals
from ..config import EGO_TARGETS as EGO
from ..posterior import has_posterior, posterior_spread, scored_prediction
from ..stats import hierarchical_bootstrap
from ..tables import interval_cell, md_table, write_csv
from .context import StudyContext

COVERAGE = 0.9  # the intervals' nominal coverage


def coverage_rows(study: StudyContext, domain: str, kind: str, shutter: str, s, y: np.ndarray,
                  seqs: np.ndarray) -> list[dict]:
    """Per axis, the motion-field network's test coverage of its COVERAGE posterior-scaled intervals (scored up to
    the frame's sign through a global shutter, as the axis rows) and the share of frames the frame narrowed
    (observable), each with its interval over test sequences and seeds; none for a model without a posterior."""
    tag = f"mfnet_{domain[3:]}"
    hits, obs = [], []
    for k in range(study.n_seeds(tag)):
        model, cal = study.model(tag, k), study.calibration(tag, k)
        if not has_posterior(model) or "posterior_residuals" not in cal:
            return []
        value, sd, o = posterior_spread(model, s.images, s.exposure_s)
        lo, hi = intervals(cal, scored_prediction(model, value, y), sd, COVERAGE, "posterior", EGO)
        hits.append((y >= lo) & (y <= hi))
        obs.append(o)
    hits, obs = np.stack(hits).astype(float), np.stack(obs).astype(float)  # (n_seeds, N, 6)
    rows = []
    for k, t in enumerate(EGO):
        cov = hierarchical_bootstrap(lambda si, i, k=k: float(hits[np.ix_(si, i)][..., k].mean()), len(hits), seqs,
                                     seed=study.seed)
        share = hierarchical_bootstrap(lambda si, i, k=k: float(obs[np.ix_(si, i)][..., k].mean()), len(obs), seqs,
                                       seed=study.seed)
        rows.append({"method": "motion_field", "test_set": domain, "domain": kind,
                     "shutter": shutter, "target": t, "coverage": cov[0], "coverage_lo": cov[1],
                     "coverage_hi": cov[2], "observable_share": share[0], "observable_lo": share[1],
                     "observable_hi": share[2], "nominal": COVERAGE, "n": int(len(y)),
                     "n_test_sequences": int(len(np.unique(seqs))), "n_seeds": int(len(hits))})
    return rows


def posterior_fit_rows(study: StudyContext, domain: str) -> list[dict]:
    """Per seed of a set's motion-field network, what its posterior fitted on the validation split
    (posterior.fit_posterior): the sign's temperature (0: the sure sign) and each axis's log10 variance scale (at
    the grid's top, 10, the axis answers the prior); none for a model without a posterior."""
    tag = f"mfnet_{domain[3:]}"
    rows = []
    for k in range(study.n_seeds(tag)):
        model = study.model(tag, k)
        if not has_posterior(model):
            return []
        t = float(model.sign_temperature) if not model.sign_in_frame else float("nan")
        rows.append({"test_set": domain, "seed_index": k, "sign_temperature": t,
                     **{f"log10_scale_{a}": float(np.log10(v)) for a, v in zip(EGO, model.axis_var_scale.tolist())}})
    return rows


def coverage_lines(res: dict, out: Path) -> list[str]:
    """coverage.csv and its report section: per set and axis the test coverage and the observable share (empty where
    no model has a posterior)."""
    cov = pd.DataFrame(res.get("coverage", []))
    if not len(cov):
        return []
    write_csv(out / "coverage.csv", cov)
    cell = cov.assign(cell=[f"{interval_cell(c, lo, hi)}; obs {interval_cell(o, olo, ohi)}" for c, lo, hi, o, olo,
                            ohi in zip(cov.coverage, cov.coverage_lo, cov.coverage_hi, cov.observable_share,
                                       cov.observable_lo, cov.observable_hi)])
    piv = cell.pivot_table(index="test_set", columns="target", values="cell", aggfunc="first")
    return ["", f"## The motion-field network's {COVERAGE:.0%} intervals: test coverage; obs: share of frames "
            "whose axis the frame narrowed (the rest answer the prior)", "",
            md_table(piv.reindex(columns=list(EGO)).reset_index())]


def posterior_fit_lines(res: dict, out: Path) -> list[str]:
    """posterior_fit.csv and its report section: each model's fitted sign temperature (to 3 significant figures:
    the candidates span 1e-6 to 1e8) and axis scales (empty where no model has a posterior)."""
    fit = pd.DataFrame(res.get("posterior_fit", []))
    if not len(fit):
        return []
    fit = fit.reindex(columns=["test_set", "seed_index", "sign_temperature", *(f"log10_scale_{a}" for a in EGO)])
    write_csv(out / "posterior_fit.csv", fit)
    shown = fit.round({f"log10_scale_{a}": 3 for a in EGO}).assign(
        sign_temperature=[f"{t:.3g}" if np.isfinite(t) else "–" for t in fit.sign_temperature])
    return ["", "## The posterior fitted on the validation split, per model (posterior_fit.csv)", "",
            "sign_temperature: through a global shutter, the temperature of the sign's evidence (0: the more "
            "probable sign outright; above 0 the two signs mixed); log10_scale: each axis's variance scale of "
            "the frame's estimate (10, the grid's top: the axis answers the prior).", "", md_table(shown)]
