"""Environment throughput: single env, vector env at N = 1, 64, 1024, and one dynamics call.

Run: python benchmarks/bench_env.py   (prints medians over repeats; goals in the README)
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import psp3_gym  # noqa: F401  (registers PSP3-v0)


def median_rate(fn, steps: int, repeats: int = 5) -> float:
    """Median over ``repeats`` of ``steps / seconds`` for ``fn(steps)``."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(steps)
        rates.append(steps / (time.perf_counter() - start))
    return float(np.median(rates))


def single_env_rate(noise_level: float = 0.25) -> float:
    env = gym.make("PSP3-v0", noise_level=noise_level)
    env.reset(seed=0)
    action = np.full(3, 87.0)

    def run(n):
        for _ in range(n):
            *_, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    run(100)
    return median_rate(run, 3000)


def vector_env_rate(num_envs: int, noise_level: float = 0.25) -> float:
    env = gym.make_vec("PSP3-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", noise_level=noise_level)
    env.reset(seed=0)
    actions = np.full((num_envs, 3), 87.0)

    def run(n):
        for _ in range(n):
            env.step(actions)

    run(10)
    steps = max(20, 20000 // num_envs)
    return median_rate(run, steps) * num_envs


def dynamics_time_us() -> float:
    robot = psp3_gym.PSP3Robot()
    q, dq = np.array([0.30, 0.33, 0.28]), np.array([0.1, -0.2, 0.05])
    robot.dynamics(q, dq)
    times = []
    for _ in range(20000):
        start = time.perf_counter()
        robot.dynamics(q, dq)
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def main() -> None:
    single = single_env_rate()
    print(f"single env (gym.make, wrappers included): {single:,.0f} steps/s   (goal 10,000; ratio {single / 1e4:.2f})")
    for n in (1, 64, 1024):
        rate = vector_env_rate(n)
        print(f"vector env N={n:5d}: {rate:,.0f} env-steps/s" + (
            f"   (goal 200,000; ratio {rate / 2e5:.2f})" if n == 1024 else ""))
    print(f"robot.dynamics(q, dq), one state: median {dynamics_time_us():.2f} us")


if __name__ == "__main__":
    main()
