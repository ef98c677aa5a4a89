"""Experiments: running scenarios, metrics, results, sweeps (block 8).

Importing this package registers the built-in scenario kinds (see :mod:`curvetrack.experiments.kind`)."""

from curvetrack.experiments import cascade, dmpc  # noqa: F401 - each registers its kind(s)
