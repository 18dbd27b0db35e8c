"""Cold start: the first-call compile time of the numba kernels, and what a second process pays.

Each measurement runs ``python -c`` in a fresh process with ``NUMBA_CACHE_DIR`` pointing to
a new folder: the first process compiles every kernel the main job needs and writes the
on-disk cache, the second (same folder) loads it, as a ``psp3-eval`` worker process does.
Timed: imports; a ``PSP3-v0`` reset and step (the task kernel); a vector env step; the
robot's model functions; a CTC step; a fitted T1 and IT2 fuzzy CTC step.

    python benchmarks/bench_cold_start.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

PROBE = r"""
import json, time, warnings
t0 = time.perf_counter()
import numpy as np
import psp3_gym, controllers
t1 = time.perf_counter()
env = psp3_gym.PSP3Env(noise_level=0.25)
obs, info = env.reset(seed=0)
env.step(np.full(3, 87.0))
t2 = time.perf_counter()
venv = psp3_gym.PSP3VectorEnv(num_envs=4, noise_level=0.25)
venv.reset(seed=0)
venv.step(np.full((4, 3), 87.0))
t3 = time.perf_counter()
robot = env.robot
robot.dynamics(obs[:3], obs[3:6]); robot.tip_jacobian(obs[:3]); robot.inverse_kinematics(robot.tool_tip(obs[:3]))
t4 = time.perf_counter()
controllers.make("ctc").predict(obs, model=info["model"])
t5 = time.perf_counter()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    for name in ("t1-fctc", "it2-fctc"):
        c = controllers.make(name)
        c.fit(training_noise=0.25, seed=0)
        c.predict(obs)
t6 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "env reset+step": t2 - t1, "vector env step": t3 - t2,
                  "robot model": t4 - t3, "ctc step": t5 - t4, "fuzzy fit+step": t6 - t5, "total": t6 - t0}))
"""


def probe(cache: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cold, warm = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(probe(cache))
            warm.append(probe(cache))
    print(f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}; medians of {args.repeats} (s)")
    print(f"{'':18s} {'first process':>14s} {'second process':>15s}")
    for key in cold[0]:
        print(f"{key:18s} {statistics.median(c[key] for c in cold):14.2f} {statistics.median(w[key] for w in warm):15.2f}")


if __name__ == "__main__":
    main()
