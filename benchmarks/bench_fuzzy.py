"""Wall time of one single-sample evaluation of the fuzzy approximators.

21 outputs (the elements of M, C, G) x 16 rules (4 inputs, 2 sets each), type-1
(delta = 0, s = 0) and IT2 (delta = 0.1 L, s = 0.25 |c|) systems fitted by
``fit_fuzzy_system`` to synthetic data. Prints median and p99 of
``time.perf_counter`` over ``--calls`` calls after warm-up, and the IT2 / T1 ratio.

    python benchmarks/bench_fuzzy.py [--calls 50000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controllers.fuzzy import IntervalFuzzySystem
from controllers.rule_learning import fit_fuzzy_system

N_INPUTS, N_OUTPUTS = 4, 21


def build_systems(seed: int = 0) -> tuple[IntervalFuzzySystem, IntervalFuzzySystem, np.ndarray]:
    """T1 and IT2 systems on the same synthetic data, and inputs to evaluate them at."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(4000, N_INPUTS)) * np.array([0.01, 0.01, 0.05, 0.05])
    W = rng.normal(size=(N_INPUTS, N_OUTPUTS))
    Y = 10.0 + np.sin(X / X.std(axis=0) @ W)
    t1, _ = fit_fuzzy_system(X, Y, blur_fraction=0.0, noise_level=0.0)
    it2, _ = fit_fuzzy_system(X, Y, blur_fraction=0.1, noise_level=0.25)
    return t1, it2, X[:1000].copy()


def time_calls(system: IntervalFuzzySystem, inputs: np.ndarray, n_calls: int) -> np.ndarray:
    """Per-call wall times (s) of system.evaluate(x) on one sample, cycling over inputs."""
    for x in inputs[:100]:  # warm-up: compilation, caches
        system.evaluate(x)
    times = np.empty(n_calls)
    n_inputs = inputs.shape[0]
    for i in range(n_calls):
        x = inputs[i % n_inputs]
        t0 = time.perf_counter()
        system.evaluate(x)
        times[i] = time.perf_counter() - t0
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=50_000, help="timed calls per system (>= 20000)")
    args = parser.parse_args()
    if args.calls < 20_000:
        parser.error("--calls must be >= 20000")
    t1, it2, inputs = build_systems()
    medians = {}
    print(f"single-sample evaluate, {N_OUTPUTS} outputs x {it2.grid.n_rules} rules, {args.calls} calls")
    for name, system in (("T1", t1), ("IT2", it2)):
        times = time_calls(system, inputs, args.calls) * 1e6
        medians[name] = np.median(times)
        print(f"{name:>4}: median {medians[name]:6.2f} us   p99 {np.percentile(times, 99):6.2f} us")
    print(f"IT2 / T1 median ratio: {medians['IT2'] / medians['T1']:.2f}")


if __name__ == "__main__":
    main()
