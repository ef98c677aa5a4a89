"""The dissertation's runs at full length, and their tables (the results pages of Sec. 5.1 and 5.2).

    python benchmarks/reference.py --only 5.1 [--docs]    # the cascade: 12 runs, under a minute
    python benchmarks/reference.py --only 5.2 [--docs]    # the DMPC with Ipopt: 13 runs, about 15 min
    python benchmarks/reference.py --only 5.2 --solver fast [--docs]   # the same with the fast backend, ~30 s
    python benchmarks/reference.py --sweeps [--docs]      # and the figure-eight start studies (~6 min)

Sec. 5.2: every shipped ``dmpc-*`` scenario of the text (the centralized four, the distributed
small, big, 20-robot, noise and star runs) and four ``--set`` variants, with the dissertation's
solver, CasADi + Ipopt (its solve times are the table's). Sec. 5.1: the figure-eight, quad-4 and
quad-8 runs, robust and nominal, with both readings of the controller's accelerations
(``controller.acceleration``: "measured", the files', and "model"). Runs go to ``--out``
(default runs/reference); each is kept, and the tables are made from the saved runs.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import curvetrack as ct
from curvetrack.views.tables import markdown_table
from _pages import IMAGES, published  # noqa: E402 - benchmarks/ is on the path of its scripts

ROOT = Path(__file__).resolve().parents[1]
SEC_5_2 = {name: (name, []) for name in (
    "dmpc-centralized-si-exp", "dmpc-centralized-si-set", "dmpc-centralized-di-exp", "dmpc-centralized-di-set",
    "dmpc-distributed-small", "dmpc-distributed-big", "dmpc-distributed-20", "dmpc-noise", "dmpc-star")}
SEC_5_2.update({
    "dmpc-distributed-20, double": ("dmpc-distributed-20", ['robots.dynamics="double"']),
    "dmpc-star, double": ("dmpc-star", ['robots.dynamics="double"']),
    "dmpc-noise, -18 dB": ("dmpc-noise", ["noise.power_db=-18"]),
    "dmpc-noise, -13 dB": ("dmpc-noise", ["noise.power_db=-13"]),
})
READINGS = ("measured", "model")
# The figures the results pages show: docs/img/NAME <- the run's own figure.
FIGURES = {
    "5.1": {"quad-figure-eight-robust-error.png": "quad-figure-eight-robust-measured/tracking_error.png",
            "quad-figure-eight-nominal-error.png": "quad-figure-eight-nominal-measured/tracking_error.png",
            "quad-figure-eight-robust-3d.png": "quad-figure-eight-robust-measured/trajectories_3d.png",
            "quad-figure-eight-robust-inputs.png": "quad-figure-eight-robust-measured/inputs.png",
            "quad-4-3d.png": "quad-4-robust-measured/trajectories_3d.png", "quad-4-W.png": "quad-4-robust-measured/W.png",
            "quad-8-3d.png": "quad-8-robust-measured/trajectories_3d.png", "quad-8-W.png": "quad-8-robust-measured/W.png"},
    "5.2": {"demo-trajectories.png": "dmpc-distributed-small/trajectories.png",
            "demo-W.png": "dmpc-distributed-small/W.png", "demo-solve-time.png": "dmpc-distributed-small/solve_time.png",
            "centralized-si-set.png": "dmpc-centralized-si-set/trajectories.png",
            "distributed-20.png": "dmpc-distributed-20/trajectories.png", "star.png": "dmpc-star/trajectories.png"},
    "sweeps": {"quad-figure-eight-starts-robust.png": "quad-figure-eight-starts/box_rms_error_steady_robust.png"},
}


def publish_figures(part: str, out: Path) -> None:
    """Copy the part's run figures the results pages show into docs/img/."""
    for name, source in FIGURES[part].items():
        shutil.copy(out / source, IMAGES / name)
        print(f"wrote docs/img/{name}", file=sys.stderr)


def _run(out: Path, scenario: str, sets: list[str]) -> Path:
    if not (out / "metrics.json").exists():
        argv = [sys.executable, "-m", "curvetrack.cli", "run", scenario, "--out", str(out), "--no-report", "-q"]
        subprocess.run(argv + [a for s in sets for a in ("--set", s)], check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return out


def sec_5_2(out: Path, solver: str = "ipopt") -> str:
    tag = "" if solver == "ipopt" else f"-{solver}"
    runs = [(Path(name), ct.load(_run(out / (name.replace(", ", "_").replace(" ", "") + tag), scenario,
                                      [*sets, f'mpc.solver="{solver}"'])))
            for name, (scenario, sets) in SEC_5_2.items()]
    return ct.markdown(runs)


def _cascade(out: Path, scenario: str, robust: bool, reading: str):
    sets = [f"controller.robust={str(robust).lower()}", f'controller.acceleration="{reading}"']
    return ct.load(_run(out / f"{scenario}-{'robust' if robust else 'nominal'}-{reading}", scenario, sets))


def _window(result, lo: float, hi: float) -> np.ndarray:
    t = result.t
    return result.W[(t >= lo) & (t <= hi)]


def sec_5_1(out: Path) -> str:
    parts = []
    rows = []
    for reading in READINGS:
        for robust in (True, False):
            m = _cascade(out, "quad-figure-eight", robust, reading).metrics
            axes = ", ".join(f"{v:.3f}" for v in m.rms_position_error_axis_m)
            rows.append(["robust" if robust else "nominal", f"`{reading}`", f"{m.rms_position_error_m:.4f} m",
                         f"{m.rms_position_error_steady_m:.4f} m", f"{axes} m", sum(m.rotor_saturated_steps)])
    parts.append("**Figure-eight** (Sec. 5.1.1), 80 s:\n\n" + markdown_table(
        ["controller", "acceleration", "RMS error, whole run", "RMS error after 10 s", "RMS per axis x, y, z",
         "rotor-saturated steps"], rows))
    rows = []
    for reading in READINGS:
        for robust in (True, False):
            r = _cascade(out, "quad-4", robust, reading)
            m, during = r.metrics, _window(r, 20.0, 50.0)
            rows.append(["robust (Sim. 2)" if robust else "nominal (Sim. 1)", f"`{reading}`", m.collisions,
                         f"{m.min_pair_distance:.3f} m", f"{m.W_final:.2g}", f"{during.mean():.2g}",
                         f"{during.max():.2g}", f"{m.wall_time_s:.2f} s ({m.real_time_factor:.0f}×)"])
    parts.append("**Four quadrotors** (Sec. 5.1.2, Figs. 5.6a-d), 60 s, disturbances from 20 to 50 s:\n\n"
                 + markdown_table(["controller", "acceleration", "collisions", "closest pair", "W(t_f)",
                                   "mean W, 20-50 s", "max W, 20-50 s", "wall time (× real time)"], rows))
    rows = []
    for reading in READINGS:
        for robust in (True, False):
            r = _cascade(out, "quad-8", robust, reading)
            m = r.metrics
            at = [f"{np.interp(s, r.t, r.W):.3g}" for s in (60.0, 70.0, 80.0)]
            rows.append(["robust" if robust else "nominal", f"`{reading}`", m.collisions, f"{m.min_pair_distance:.3f} m",
                         f"{m.W_final:.3g}", " / ".join(at), f"{m.W_max:.3g}", sum(m.rotor_saturated_steps)])
    parts.append("**Eight quadrotors** (Figs. 5.6e-f), 80 s:\n\n" + markdown_table(
        ["controller", "acceleration", "collisions", "closest pair", "W(t_f)", "W at 60 / 70 / 80 s", "max W",
         "rotor-saturated steps"], rows))
    return "\n\n".join(parts)


def sweeps(out: Path) -> str:
    parts = []
    for name in ("quad-figure-eight-starts", "quad-figure-eight-varsigma"):
        subprocess.run([sys.executable, "-m", "curvetrack.cli", "sweep", name, "--out", str(out / name)], check=True,
                       stdout=subprocess.DEVNULL, cwd=ROOT)
        parts.append(ct.markdown([(out / name, ct.load(out / name))]))
    return "\n\n".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "reference")
    parser.add_argument("--only", choices=("5.1", "5.2"), help="one section only")
    parser.add_argument("--sweeps", action="store_true", help="the figure-eight start studies instead")
    parser.add_argument("--solver", choices=("ipopt", "fast"), default="ipopt",
                        help="Sec. 5.2's solver (default: the dissertation's, Ipopt)")
    parser.add_argument("--docs", action="store_true", help="also write the tables to docs/_generated/")
    args = parser.parse_args()
    if args.sweeps:
        with published("reference-figure-eight-sweeps", args.docs):
            print(sweeps(args.out))
        if args.docs:
            publish_figures("sweeps", args.out)
        return
    if args.only in (None, "5.1"):
        with published("reference-5-1", args.docs):
            print(sec_5_1(args.out))
        if args.docs:
            publish_figures("5.1", args.out)
    if args.only in (None, "5.2"):
        with published("reference-5-2" + ("" if args.solver == "ipopt" else f"-{args.solver}"), args.docs):
            print(sec_5_2(args.out, args.solver))
        if args.docs and args.solver == "ipopt":  # the dissertation's stack: its solve times are Fig. 5.9b's
            publish_figures("5.2", args.out)


if __name__ == "__main__":
    main()
