"""Trials as tasks on an existing Dask distributed cluster (``--cluster tcp://scheduler:8786``).

The cluster is optional (``pip install -e '.[cluster]'``): nothing here imports ``distributed``
until a cluster is asked for. Each trial runs in a process of its own on a worker, in a directory
of its own; its files come back with its result, and its checkpoints come back while it runs, so
workers need not share the experiment's filesystem and a trial whose worker is lost goes on from
its newest checkpoint on another."""

from .client import Task, check_cluster, cluster_map

__all__ = ["Task", "check_cluster", "cluster_map"]
