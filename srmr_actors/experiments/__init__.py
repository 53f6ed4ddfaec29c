"""The thesis' experiments (ch. 4-5): a registry of experiments, each a list of conditions and a report,
and one runner that trains and tests their trials over the cores, resumably, and writes the results."""

from .base import (
    SCALES,
    Condition,
    Experiment,
    Figure,
    Prespec,
    Report,
    Scale,
    Table,
    Trial,
    TrialRecord,
    fmt_mean_se,
    mean_se,
)
from .registry import EXPERIMENT_MODULES, experiment_names, get_experiment
from .runner import Plan, plan_experiment, retest, run_experiment, run_trial, wall_time, write_report

__all__ = [
    "EXPERIMENT_MODULES",
    "SCALES",
    "Condition",
    "Experiment",
    "Figure",
    "Plan",
    "Prespec",
    "Report",
    "Scale",
    "Table",
    "Trial",
    "TrialRecord",
    "experiment_names",
    "fmt_mean_se",
    "get_experiment",
    "mean_se",
    "plan_experiment",
    "retest",
    "run_experiment",
    "run_trial",
    "wall_time",
    "write_report",
]
