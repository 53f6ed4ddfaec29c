"""The experiment registry: a name and the module that defines it (its ``EXPERIMENT``).

To add an experiment, write a module with ``EXPERIMENT = Experiment(...)`` and add one entry here;
``srmr experiment NAME`` then runs it with the same runner (resume, processes, progress, report).
"""

from __future__ import annotations

import importlib

from .base import Experiment

__all__ = ["EXPERIMENT_MODULES", "experiment_names", "get_experiment"]

#: experiment name -> module defining ``EXPERIMENT``
EXPERIMENT_MODULES: dict[str, str] = {
    "stuck-table": "srmr_actors.experiments.stuck_table",
    "scaffolding": "srmr_actors.experiments.scaffolding",
    "aspect-ratio": "srmr_actors.experiments.aspect_ratio",
    "compare-learners": "srmr_actors.experiments.compare_learners",
    "stuck-alpha": "srmr_actors.experiments.stuck_alpha",
    "async-agreement": "srmr_actors.experiments.async_agreement",
    "async-study": "srmr_actors.experiments.async_study",
}


def experiment_names() -> tuple[str, ...]:
    return tuple(EXPERIMENT_MODULES)


def get_experiment(name: str) -> Experiment:
    """The registered experiment ``name``; a clear error for an unknown one."""
    if name not in EXPERIMENT_MODULES:
        raise ValueError(f"experiment {name!r}: use one of {', '.join(EXPERIMENT_MODULES)}")
    experiment = importlib.import_module(EXPERIMENT_MODULES[name]).EXPERIMENT
    if not isinstance(experiment, Experiment) or experiment.name != name:
        raise RuntimeError(f"{EXPERIMENT_MODULES[name]}.EXPERIMENT is not the experiment {name!r}")
    return experiment
