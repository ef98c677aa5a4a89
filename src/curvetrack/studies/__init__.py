"""Studies over many runs: Monte Carlo sweeps on dask (:mod:`~curvetrack.studies.sweep`) and the
speed figures (``curvetrack bench``: :mod:`~curvetrack.studies.bench`,
:mod:`~curvetrack.studies.contention`)."""
