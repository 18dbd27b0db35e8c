"""Wall time of ``psp3-eval all`` on its defaults (goal: under 5 minutes on 2 cores with --jobs 2).

Runs into a fresh temporary folder (so nothing is resumed) unless ``--out`` names a new
or empty folder to keep the results in.

    python benchmarks/bench_all.py [--jobs 2] [--out results/paper]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from evaluate.cli import main


def bench(out: Path, jobs: int) -> float:
    """Seconds taken by ``psp3-eval all --out OUT --jobs JOBS``."""
    start = time.perf_counter()
    main(["all", "--out", str(out), "--jobs", str(jobs)])
    return time.perf_counter() - start


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="new or empty folder to keep the results in")
    args = parser.parse_args()
    if args.out is not None and args.out.exists() and any(args.out.iterdir()):
        parser.error(f"--out {args.out} is not empty: a benchmark must not resume earlier runs")
    with tempfile.TemporaryDirectory() as tmp:
        seconds = bench(args.out or Path(tmp), args.jobs)
    print(f"psp3-eval all --jobs {args.jobs}: {seconds:.1f} s wall time")
