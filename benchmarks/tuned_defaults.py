"""The studies that chose ``mpc.tuning = "tuned"`` (docs/explanation/dmpc-speed.md), from their directories.

    curvetrack tune dmpc-baseline --set 'mpc.avoidance="set"' \\
        --across 'curve.name=quartic-small|quartic-big|star' --trials 30 --seeds 3 --out runs/tune-single
    curvetrack tune dmpc-baseline --set 'mpc.avoidance="set"' --set 'robots.dynamics="double"' \\
        --across 'curve.name=quartic-small|quartic-big|star' --trials 30 --seeds 3 --out runs/tune-double
    .venv/bin/python benchmarks/tuned_defaults.py runs/tune-single runs/tune-double --docs

For each study: its size, the chosen trial's settings against Sec. 5.2's, its scores on the
tuning seeds and on the held-out ones beside the scenario's own settings on the same held-out
seeds, and the Pareto front's figure (copied to docs/img/tune-<dynamics>.png). It also checks
that the chosen settings are the ones ``mpc.tuning = "tuned"`` applies.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import IMAGES, published  # noqa: E402


def _cells(score: dict | None, objectives: list[str]) -> list[str]:
    if score is None:
        return ["-"] * (len(objectives) + 1)
    return [format(score["values"][name], ".3g") for name in objectives] + [f"{score['collisions']} in {score['runs']}"]


def report(directory: Path, docs: bool) -> None:
    from curvetrack.scenario.dmpc import TUNED

    summary = json.loads((directory / "tune.json").read_text(encoding="utf-8"))
    dynamics = summary["base_scenario"].get("robots", {}).get("dynamics", "single")
    objectives = summary["objectives"]
    chosen = summary["chosen"]
    across = summary["across"]
    print(f"### {dynamics} integrators\n")
    print(f"`{directory.name}`: {summary['trials_finished']} trials of {summary['seeds']} seeds"
          + "".join(f" × {len(values)} values of `{key}` ({', '.join(values)})" for key, values in _pairs(across))
          + f"; held-out: {summary['held_out_seeds']} seeds (+{summary['held_out_offset']}) on each; "
          f"chosen: trial {chosen['number']}.\n")
    print("| setting | Sec. 5.2 | chosen |\n|---|---|---|")
    for key, value in chosen["params"].items():
        base = summary["base"]["params"].get(key)
        print(f"| `{key}` | {_value(base)} | {_value(value)} |")
    print()
    print("| settings, seeds | " + " | ".join(objectives) + " | collisions |\n|---|" + "---|" * (len(objectives) + 1))
    print("| chosen, tuning | " + " | ".join(_cells(chosen["tuning"], objectives)) + " |")
    print("| chosen, held-out | " + " | ".join(_cells(chosen["held_out"], objectives)) + " |")
    print("| Sec. 5.2, held-out | " + " | ".join(_cells(summary["base"]["held_out"], objectives)) + " |")
    applied = {f"mpc.{k}": v for k, v in TUNED[dynamics].items()}
    same = all(applied.get(k) == v for k, v in chosen["params"].items())
    print(f"\n`mpc.tuning = \"tuned\"` applies {'these' if same else 'OTHER'} settings for {dynamics} integrators"
          + ("" if same else f" ({applied})") + ".\n")
    if docs:
        target = IMAGES / f"tune-{dynamics}.png"
        shutil.copyfile(directory / "pareto.png", target)
        print(f"![the study's trials and Pareto front, {dynamics} integrators](../img/{target.name})\n")


def _pairs(across) -> list:
    """tune.json's ``across``: a list of [key, values] (the first studies wrote one pair bare)."""
    if not across:
        return []
    return [across] if isinstance(across[0], str) else across


def _value(value) -> str:
    return format(value, ".4g") if isinstance(value, float) else f"`{json.dumps(value)}`"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("studies", type=Path, nargs="+", help="tune output directories (tune.json)")
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/tuned-defaults.md and the figures")
    args = parser.parse_args()
    with published("tuned-defaults", args.docs):
        for directory in args.studies:
            report(directory, args.docs)


if __name__ == "__main__":
    main()
