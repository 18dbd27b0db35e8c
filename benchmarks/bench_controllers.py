"""Paper Table 3 on this machine: wall time of one control step of each controller.

The CTC step includes evaluating M, C, G (robot.dynamics) and the Eq. 17 perturbation, as
a real CTC must compute its model every step. Run: python benchmarks/bench_controllers.py
"""

from __future__ import annotations

import time
import warnings

import numpy as np

import controllers
from psp3_gym.env import PSP3Env
from psp3_gym.noise import perturb_model

BUDGET_US = 2000.0  # the paper's real-time budget per control step


def recorded_states(steps: int = 2000):
    """Observations along the ellipse (CTC at alpha 0.25)."""
    env = PSP3Env(noise_level=0.25)
    obs, info = env.reset(seed=0)
    ctc = controllers.make("ctc")
    out = []
    for _ in range(steps):
        out.append(obs)
        obs, *_, info = env.step(ctc.predict(obs, model=info["model"])[0])
    return np.array(out), env.robot


def step_times_us(step, observations, repeats: int = 10) -> np.ndarray:
    for o in observations[:200]:
        step(o)
    times = []
    for _ in range(repeats):
        for o in observations:
            start = time.perf_counter()
            step(o)
            times.append(time.perf_counter() - start)
    return np.array(times) * 1e6


def main() -> None:
    observations, robot = recorded_states()
    rng = np.random.default_rng(0)
    steps = {}
    pd = controllers.make("pd")
    steps["pd"] = lambda o: pd.predict(o)
    ctc = controllers.make("ctc")

    def ctc_step(o):
        M, C, G = perturb_model(*robot.dynamics(o[0:3], o[3:6]), 0.25, rng)
        return ctc.predict(o, model={"M": M, "C": C, "G": G})

    steps["ctc"] = ctc_step
    for name in ("t1-fctc", "it2-fctc"):
        ctrl = controllers.make(name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctrl.fit(training_noise=0.25, seed=0)
        steps[name] = ctrl.predict
    medians = {}
    print(f"{'controller':10s} {'median us':>10s} {'p99 us':>8s} {'share of 2 ms':>14s}")
    for name, step in steps.items():
        t = step_times_us(step, observations)
        medians[name] = np.median(t)
        print(f"{name:10s} {medians[name]:10.1f} {np.percentile(t, 99):8.1f} {medians[name] / BUDGET_US:14.2%}")
    print(f"IT2 / T1 median ratio: {medians['it2-fctc'] / medians['t1-fctc']:.2f}  (goal <= 3; paper 10)")
    print(f"IT2 median: {medians['it2-fctc']:.1f} us  (goal <= 50)")


if __name__ == "__main__":
    main()
