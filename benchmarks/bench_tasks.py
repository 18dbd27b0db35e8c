"""Cost of the path distribution beside the work every env does anyway.

- ``draw``: one ``TRAINING.draw(rng)`` (redraws included), CPU time per draw over a block
  of draws from one stream;
- ``fixed path``: ``ellipse().joint_trajectory(robot, 1e-3)``, the reference table a
  ``PSP3Env`` builds once for a fixed path (a reset on a drawn path builds its own too);
- ``env``: constructing ``PSP3Env()`` (it builds that table);
- ``distribution``: constructing ``PathDistribution()`` (its validation; done once at
  import for ``TRAINING``, the only cost the module adds to code that does not draw).

Every figure is the median of ``--repeats`` timed blocks of CPU time (``time.process_time``,
less sensitive to the shared machine's load than wall time); the load average is printed.

    python benchmarks/bench_tasks.py [--repeats 7] [--draws 50]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from psp3_gym import PSP3Env, PSP3Robot, ellipse
from psp3_gym.tasks import TRAINING, PathDistribution


def median_cpu_seconds(fn, repeats: int) -> float:
    """Median CPU time (s) of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--draws", type=int, default=50, help="draws per timed block")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}")
    rng = np.random.default_rng(0)
    robot, path = PSP3Robot(), ellipse()
    draw = median_cpu_seconds(lambda: [TRAINING.draw(rng) for _ in range(args.draws)], args.repeats) / args.draws
    fixed = median_cpu_seconds(lambda: path.joint_trajectory(robot, 1e-3), args.repeats)
    env = median_cpu_seconds(PSP3Env, args.repeats)
    distribution = median_cpu_seconds(PathDistribution, args.repeats)
    print(f"draw (CPU, median of {args.repeats} blocks of {args.draws}): {1e3 * draw:.2f} ms")
    print(f"fixed path's 1 ms joint trajectory (4 s ellipse): {1e3 * fixed:.2f} ms; draw / fixed = {draw / fixed:.2f}")
    print(f"PSP3Env(): {1e3 * env:.2f} ms; PathDistribution(): {1e3 * distribution:.2f} ms "
          f"(ratio {distribution / env:.2f})")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
