"""The study's experiments, one module each: what it computes (`run(study)`) and how it reports (`report`).

A module holds NAME, TITLE, `run(study) -> dict` (the results JSON), `report(res, out) -> list[str]`
(tables, figures, README lines), `headline(res) -> list[dict]` (rows of reports/README.md),
USES_MODELS (the trained model tags `run` reads, so `velnet run` can train them first), and
optionally `controls(res)` (rows of the controls table), DOMAINS / MODELS it adds to the
study's shared ones, and SEEDED_MODELS (tags trained with study.seeds seeds, or with the study key
named by SEEDS_KEY; `run` reads them with study.predict_seeds). A module that runs a subset of its sets by a
study key says which by `models_used(s)` and `domains_used(s)` (exp10's study.exp10_sets). A new experiment is a new module
and one line here.
"""

from __future__ import annotations

import importlib

MODULES = {
    "exp1": "exp1_velocity",
    "exp2": "exp2_blur_probe",
    "exp3": "exp3_context",
    "exp4": "exp4_cross_domain",
    "exp5": "exp5_constrained",
    "exp6": "exp6_blur_strength",
    "exp6_size": "exp6_training_size",
    "exp7": "exp7_blur_swap",
    "exp8": "exp8_ego_motion",
    "exp9": "exp9_camera",
    "exp9_exposure": "exp9_exposure_input",
    "exp10": "exp10_motion_field",
    "exp11": "exp11_bound",
}
EXPERIMENT_NAMES = tuple(MODULES)


def uses_models(mod, s=None) -> tuple[str, ...]:
    """Every trained model tag an experiment module reads: USES_MODELS and SEEDED_MODELS, or, where the module
    chooses them by the study's config (StudyConfig s), its `models_used(s)`."""
    if s is not None and hasattr(mod, "models_used"):
        return tuple(mod.models_used(s))
    return tuple(dict.fromkeys((*mod.USES_MODELS, *getattr(mod, "SEEDED_MODELS", ()))))


def own_domains(mod, s=None) -> tuple[str, ...]:
    """The domains an experiment module adds and reads (its DOMAINS, or `domains_used(s)` at a study's config)."""
    if s is not None and hasattr(mod, "domains_used"):
        return tuple(mod.domains_used(s))
    return tuple(getattr(mod, "DOMAINS", {}))


def experiment(name: str):
    """The module of experiment `name` (imported on first use)."""
    return importlib.import_module(f"{__name__}.{MODULES[name]}")
