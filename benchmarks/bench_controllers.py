"""Paper Table 3 on this machine: wall time of one control step of each controller, beside
release 0.1.0's figures measured on this machine (``benchmarks/baseline.json``).

Rows: ``pd``, ``pd-g``; ``ctc`` (the law alone, on a given model) and ``ctc+model`` (the
law plus evaluating ``M, C, G`` with ``robot.dynamics`` and the Eq. 17 perturbation, as a
real CTC must every step: what 0.1.0's ``ctc`` figure measured); ``t1-fctc``, ``it2-fctc``
(rules fitted at 25 % training noise), ``it2-fctc`` with run-time noise, and a stack of 20
IT2 controllers (seeds 0-19) on a (20, 15) batch, per call and per row. The controllers built
for uncertainty: ``pid-g``, ``ctc-i`` (law alone, like ``ctc``), ``smc`` (law plus its
regressor bound, on a given model), ``smc+model`` (plus evaluating the model, as ``ctc+model``)
and ``adaptive-ctc`` (its regressor and update; it needs no model). Issue 20's goal:
``adaptive-ctc`` <= 3 x the CTC step, judged against ``ctc+model`` (both evaluate the model
at the measured state every step); the ratio to the law alone is printed too.

Goals (issue 13) were set on the machine where 0.1.0 measured IT2 21.6, T1 16.1 and CTC
with its model 15.6 us: IT2 <= 12 us, T1 <= 8 us, IT2 / T1 <= 1.5, CTC law <= 5 us. This
VM runs Python about 3x slower, so each goal is judged by the ratio to the 0.1.0 figure
measured here: IT2 <= 12 / 21.6, T1 <= 8 / 16.1, CTC law <= 5 / 15.6 of 0.1.0's CTC. The
load average is printed before and after (the machine is shared).

    python benchmarks/bench_controllers.py [--repeats 10]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

import controllers
from psp3_gym.env import PSP3Env
from psp3_gym.noise import perturb_model

BUDGET_US = 2000.0  # the paper's real-time budget per control step
BASELINE = json.loads((Path(__file__).parent / "baseline.json").read_text())
GOALS = {"t1-fctc": ("t1-fctc", 8.0 / 16.1), "it2-fctc": ("it2-fctc", 12.0 / 21.6), "ctc": ("ctc", 5.0 / 15.6)}
"""Row: (0.1.0 row it is compared with, largest ratio to that 0.1.0 median)."""
STACK = 20


def recorded_states(steps: int = 2000):
    """Observations and models along the ellipse (CTC at alpha 0.25)."""
    env = PSP3Env(noise_level=0.25)
    obs, info = env.reset(seed=0)
    ctc = controllers.make("ctc")
    observations, models = [], []
    for _ in range(steps):
        observations.append(obs)
        models.append(info["model"])
        obs, *_, info = env.step(ctc.predict(obs, model=info["model"])[0])
    return np.array(observations), models, env.robot


def fitted(name: str, seed: int = 0, **kwargs) -> controllers.Controller:
    ctrl = controllers.make(name, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unreached rules
        ctrl.fit(training_noise=0.25, seed=seed)
    return ctrl


def step_times_us(rows: dict, repeats: int) -> dict[str, np.ndarray]:
    """Wall time (us) of each call of each row's ``step(*inputs[k])``, after a warm-up pass.
    The rows take turns pass by pass, so a burst of load on the shared machine spreads over
    all of them instead of skewing one row's median."""
    for step, inputs in rows.values():
        for args in inputs[:200]:
            step(*args)
    times: dict[str, list] = {name: [] for name in rows}
    for _ in range(repeats):
        for name, (step, inputs) in rows.items():
            for args in inputs:
                start = time.perf_counter()
                step(*args)
                times[name].append(time.perf_counter() - start)
    return {name: np.array(t) * 1e6 for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10, help="passes over the 2000 recorded states")
    args = parser.parse_args()
    load_before = os.getloadavg()
    observations, models, robot = recorded_states()
    rng = np.random.default_rng(0)
    single = list(zip(observations, models, strict=True))
    pd, pdg, ctc = controllers.make("pd"), controllers.make("pd-g"), controllers.make("ctc")

    def ctc_with_model(o, _):
        M, C, G = perturb_model(*robot.dynamics(o[0:3], o[3:6]), 0.25, rng)
        return ctc.predict(o, model={"M": M, "C": C, "G": G})

    pidg, ctci, smc, adaptive = (controllers.make(n) for n in ("pid-g", "ctc-i", "smc", "adaptive-ctc"))

    def smc_with_model(o, _):
        M, C, G = perturb_model(*robot.dynamics(o[0:3], o[3:6]), 0.25, rng)
        return smc.predict(o, model={"M": M, "C": C, "G": G})

    t1, it2 = fitted("t1-fctc"), fitted("it2-fctc")
    it2_noise = fitted("it2-fctc", runtime_noise=0.25)
    stack = controllers.make("it2-fctc").stack([fitted("it2-fctc", seed=s) for s in range(STACK)])
    batches = [(observations[k:k + STACK], None) for k in range(0, len(observations) - STACK, 10)]
    rows = {
        "pd": (lambda o, m: pd.predict(o), single),
        "pd-g": (lambda o, m: pdg.predict(o, model=m), single),
        "ctc": (lambda o, m: ctc.predict(o, model=m), single),
        "ctc+model": (ctc_with_model, single),
        "pid-g": (lambda o, m: pidg.predict(o, model=m), single),
        "ctc-i": (lambda o, m: ctci.predict(o, model=m), single),
        "smc": (lambda o, m: smc.predict(o, model=m), single),
        "smc+model": (smc_with_model, single),
        "adaptive-ctc": (lambda o, m: adaptive.predict(o), single),
        "t1-fctc": (lambda o, m: t1.predict(o), single),
        "it2-fctc": (lambda o, m: it2.predict(o), single),
        "it2-fctc noise": (lambda o, m: it2_noise.predict(o), single),
        f"it2 stack {STACK}": (lambda o, m: stack.predict(o), batches),
    }
    base = BASELINE["controller_step_median_us"]
    base_p99 = BASELINE["controller_step_p99_us"]
    compared = {"ctc+model": "ctc"}
    medians = {}
    print(f"{'controller':16s} {'median us':>9s} {'p99 us':>8s} {'0.1.0 median':>12s} {'0.1.0 p99':>9s} "
          f"{'ratio':>6s} {'goal':>6s} {'share of 2 ms':>13s}")
    for name, t in step_times_us(rows, args.repeats).items():
        medians[name] = median = float(np.median(t))
        old = compared.get(name, name)
        was, was_p99 = (f"{base[old]:12.1f}", f"{base_p99[old]:9.1f}") if old in base else (f"{'-':>12s}", f"{'-':>9s}")
        goal_row, goal = GOALS.get(name, (old, None))
        ratio = f"{median / base[goal_row]:6.2f}" if goal_row in base else f"{'-':>6s}"
        goal_text = f"{goal:6.2f}" if goal else f"{'':6s}"
        print(f"{name:16s} {median:9.1f} {np.percentile(t, 99):8.1f} {was} {was_p99} {ratio} {goal_text} "
              f"{median / BUDGET_US:13.2%}")
    print(f"{'':16s} (ratio: median / 0.1.0 median on this VM; ctc's is to 0.1.0's ctc+model, its only figure)")
    per_row = medians[f"it2 stack {STACK}"] / STACK
    print(f"IT2 stack of {STACK}: {per_row:.2f} us per row ({medians['it2-fctc'] / per_row:.1f} x fewer than single calls)")
    for row in ("ctc+model", "ctc"):
        ratio = medians["adaptive-ctc"] / medians[row]
        goal = " (goal <= 3: " + ("met)" if ratio <= 3 else "NOT met)") if row == "ctc+model" else ""
        print(f"adaptive-ctc / {row} median ratio: {ratio:.2f}{goal}")
    ratio = medians["it2-fctc"] / medians["t1-fctc"]
    print(f"IT2 / T1 median ratio: {ratio:.2f} (goal <= 1.5; 0.1.0 here "
          f"{base['it2-fctc'] / base['t1-fctc']:.2f}; paper 10)")
    for name, (old, goal) in GOALS.items():
        verdict = "met" if medians[name] / base[old] <= goal else "NOT met"
        print(f"goal {name}: ratio {medians[name] / base[old]:.2f} <= {goal:.2f} {verdict}")
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {tuple(round(x, 2) for x in load_before)}, "
          f"after {tuple(round(x, 2) for x in load_after)} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
