"""A finished sweep's configuration table and box plots, for the documentation.

    python benchmarks/published_sweep.py NAME SWEEP_DIR     # docs/_generated/sweep-NAME.md, docs/img/NAME-box_W_final_*.png

The table is the sweep kind's configuration table (the one ``curvetrack report --markdown``
prints), from the sweep's own collisions.csv.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import curvetrack as ct
from curvetrack.views.tables import markdown_table
from _pages import IMAGES, published  # noqa: E402 - benchmarks/ is on the path of its scripts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="what the page includes: sweep-NAME.md")
    parser.add_argument("sweep", type=Path, help="the sweep's output directory")
    args = parser.parse_args()
    sweep = ct.load(args.sweep)
    with published(f"sweep-{args.name}", True):
        print(markdown_table(*sweep.table()))
    for figure in sorted(args.sweep.glob("box_W_final_*.png")):  # the box plot the page shows
        shutil.copy(figure, IMAGES / f"{args.name}-{figure.name}")


if __name__ == "__main__":
    main()
