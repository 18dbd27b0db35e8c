"""Wall time of ``psp3-eval all`` on its defaults (20 seeds), beside release 0.1.0's (5 seeds) on this VM.

Runs into a fresh temporary folder (so nothing is resumed) unless ``--out`` names a new or
empty folder to keep the results in. The numba cache is warm (run once before to compile).

    python benchmarks/bench_all.py [--jobs 2] [--out results/paper]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from evaluate.cli import main

BASELINE = json.loads(Path(__file__).with_name("baseline.json").read_text())


def bench(out: Path, jobs: int) -> tuple[float, int]:
    """Seconds taken by ``psp3-eval all --out OUT --jobs JOBS`` and the number of runs."""
    start = time.perf_counter()
    status = main(["all", "--out", str(out), "--jobs", str(jobs)])
    seconds = time.perf_counter() - start
    if status != 0:
        raise SystemExit(f"psp3-eval all exited {status}")
    return seconds, len(json.loads((out / "results.json").read_text())["runs"])


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="new or empty folder to keep the results in")
    args = parser.parse_args()
    if args.out is not None and args.out.exists() and any(args.out.iterdir()):
        parser.error(f"--out {args.out} is not empty: a benchmark must not resume earlier runs")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    with tempfile.TemporaryDirectory() as tmp:
        seconds, runs = bench(args.out or Path(tmp), args.jobs)
    old = BASELINE["eval_all_5_seeds_jobs2_s"]
    print(f"psp3-eval all --jobs {args.jobs}: {seconds:.1f} s wall time, {runs} runs (20 seeds); load average at "
          f"the start {load}")
    print(f"0.1.0 on this VM: {old} s for 5 seeds -> {seconds / old:.2f} x its time")
