"""The speed figures of the documentation: ``curvetrack bench`` (every backend on the recorded local
problems, the cascade's real-time factors, the DMPC's time per cycle) and, with ``--contention``,
the kernels on a busy machine; both measured side by side in one run.

    python benchmarks/speed.py [--contention] [--docs]     # about 1.5 min (2 min with --contention)
"""

from __future__ import annotations

import argparse

from curvetrack.studies.bench import bench_report
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contention", action="store_true", help="the kernels under competing processes instead")
    parser.add_argument("--docs", action="store_true", help="also write the tables to docs/_generated/")
    args = parser.parse_args()
    report, text = bench_report(contention=args.contention)
    with published("speed-contention" if args.contention else "speed", args.docs):
        print(text)


if __name__ == "__main__":
    main()
