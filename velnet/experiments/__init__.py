"""The study's experiments, one module each: what it computes (`run(study)`) and how it reports (`report`).

A module holds NAME, TITLE, `run(study) -> dict` (the results JSON), `report(res, out) -> list[str]`
(tables, figures, README lines), `headline(res) -> list[dict]` (rows of reports/README.md),
USES_MODELS (the trained model tags `run` reads, so `velnet run` can train them first), and
optionally `controls(res)` (rows of the controls table), DOMAINS / MODELS it adds to the
study's shared ones, and SEEDED_MODELS (tags trained with study.seeds seeds, or with the study key
named by SEEDS_KEY; `run` reads them with study.predict_seeds). SKIPPABLE names the domains a study may
leave out of it (study.skip_domains), with the models trained on them; `run` reads `kept(...)`. RENDERED_DOMAINS
names the domains whose frames it re-renders from their scene (a bound): a study refuses real data there.
`planned_work(s, test_sequences)` counts the bound work `run` will do, in velnet.study.plan's units.
A new experiment is a new module
and one line here.
"""

from __future__ import annotations

import importlib

from data_tools.config import ConfigError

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
    "exp12": "exp12_scaling",
}
EXPERIMENT_NAMES = tuple(MODULES)


def uses_models(mod, s=None) -> tuple[str, ...]:
    """Every trained model tag an experiment module reads: USES_MODELS and SEEDED_MODELS, less, at a study's config
    (StudyConfig s), those trained on the SKIPPABLE domains it skips."""
    tags = tuple(dict.fromkeys((*mod.USES_MODELS, *getattr(mod, "SEEDED_MODELS", ()))))
    if s is None:
        return tags
    skip = set(skipped(mod, s.skip_domains))
    return tuple(t for t in tags if getattr(mod, "MODELS", {}).get(t, ("",))[0] not in skip)


def own_domains(mod, s=None) -> tuple[str, ...]:
    """The domains an experiment module adds (its DOMAINS), less, at a study's config, the SKIPPABLE ones it skips."""
    skip = set(skipped(mod, s.skip_domains)) if s is not None else set()
    return tuple(d for d in getattr(mod, "DOMAINS", {}) if d not in skip)


def skipped(mod, skip: tuple[str, ...]) -> tuple[str, ...]:
    """The domains of an experiment module's SKIPPABLE that study.skip_domains leaves out."""
    can = tuple(getattr(mod, "SKIPPABLE", ()))
    return tuple(d for d in can if d not in kept(can, skip, mod.NAME)) if can else ()


def kept(skippable: tuple[str, ...], skip: tuple[str, ...], name: str) -> tuple[str, ...]:
    """The domains of an experiment's SKIPPABLE (in order) that study.skip_domains does not leave out; ConfigError
    where it leaves experiment `name` none."""
    out = tuple(d for d in skippable if d not in skip)
    if not out:
        raise ConfigError(f"study.skip_domains: leaves {name} no set (keep one of {', '.join(skippable)})")
    return out


def experiment(name: str):
    """The module of experiment `name` (imported on first use)."""
    return importlib.import_module(f"{__name__}.{MODULES[name]}")
