"""Sizes of the HTML reports and the time to their first frame in headless Chromium (the
table of docs/how-to/watch.md), and, with --animate, how long an MP4 of each run takes to write.

    python benchmarks/report_pages.py [--loads 2] [--animate]

Runs the demo, dmpc-distributed-20 (fast solver), quad-4 and quad-figure-eight at full length
and a 2-trial fig5-12 sweep (5 s trials) into a temporary directory, writes their reports and
loads each --loads times in Chromium (`chromium --headless=new --dump-dom`). The first frame is
the page's own figure: performance.now() when the player first drew (ms from navigation start).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from html import unescape

from pathlib import Path
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

CLI = [sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])"]
RUNS = {"demo": ["demo"], "dmpc-distributed-20": ["run", "dmpc-distributed-20", "--set", 'mpc.solver="fast"'],
        "quad-4": ["run", "quad-4"], "quad-figure-eight": ["run", "quad-figure-eight"]}


def load(browser: str, page: Path) -> tuple[int | None, str]:
    dom = subprocess.run([browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--dump-dom", page.resolve().as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    state = re.search(r'<pre id="ct-state"[^>]*>(.*?)</pre>', dom, re.S)
    errors = re.search(r'<pre id="ct-errors"[^>]*>(.*?)</pre>', dom, re.S)
    first = json.loads(unescape(state.group(1)))["firstFrameMs"] if state else None
    return first, unescape(errors.group(1)).strip() if errors else "no error box"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loads", type=int, default=2)
    parser.add_argument("--animate", action="store_true")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("report-pages", args.docs):
        browser = shutil.which("chromium") or shutil.which("chromium-browser")
        if browser is None:
            sys.exit("needs Chromium: apt-get install chromium")
        with tempfile.TemporaryDirectory() as root:
            pages = {}
            for name, argv in RUNS.items():
                out = Path(root) / name
                subprocess.run([*CLI, *argv, "--out", str(out), *(["-q"] if argv[0] == "run" else [])], check=True,
                               stdout=subprocess.DEVNULL)
                pages[name] = out
            sweep = Path(root) / "sweep"
            subprocess.run([*CLI, "sweep", "sweeps/fig5-12.toml", "--trials", "2", "--set", "duration=5.0", "--set",
                            'mpc.solver="fast"', "--out", str(sweep)], check=True, stdout=subprocess.DEVNULL)
            subprocess.run([*CLI, "report", str(sweep)], check=True, stdout=subprocess.DEVNULL)
            pages["fig5-12 --trials 2"] = sweep
            print("| report | size | first frame drawn | script errors |" + (" MP4 at 10 fps |" if args.animate else ""))
            print("|---|---|---|---|" + ("---|" if args.animate else ""))
            for name, directory in pages.items():
                page = directory / "report.html"
                loads = [load(browser, page) for _ in range(args.loads)]
                firsts = [f for f, _ in loads if f is not None]
                shown = f"{min(firsts)}–{max(firsts)} ms" if firsts else "-"
                errors = "none" if all(e == "" for _, e in loads) else "; ".join(e for _, e in loads if e)
                row = f"| {name} | {page.stat().st_size / 1e6:.2f} MB | {shown} | {errors} |"
                if args.animate:
                    if name in RUNS:
                        began = time.perf_counter()
                        subprocess.run([*CLI, "animate", str(directory), "--fps", "10"], check=True, stdout=subprocess.DEVNULL)
                        movie = directory / "animation.mp4"
                        row += f" {time.perf_counter() - began:.0f} s, {movie.stat().st_size / 1e6:.2f} MB |"
                    else:
                        row += " - |"
                print(row, flush=True)


if __name__ == "__main__":
    main()
