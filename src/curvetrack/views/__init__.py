"""Views of runs and sweeps, for people who would rather look than read: the figures
(:mod:`~curvetrack.views.plots`), the self-contained HTML report with its player
(:mod:`~curvetrack.views.html`), videos (:mod:`~curvetrack.views.animate`) and Markdown tables
(:mod:`~curvetrack.views.tables`). They draw what a result object holds (its arrays, scenario and
metrics) and import nothing of the runs: the results call them."""
