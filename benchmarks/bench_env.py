"""Environment throughput beside release 0.1.0's figures on this VM (``benchmarks/baseline.json``).

- single env: ``gym.make("PSP3-v0", noise_level=0.25)`` (its wrappers included) stepped
  with the actions of a recorded CTC episode, and the compiled task kernel alone at N = 1
  (``_task.advance``, the same work without Python); their ratio is the Python overhead;
- vector env at N = 1, 64, 1024 (alpha = 0.25), and at N = 1024 with a structural model
  error (every copy its own plant): the ratio to the same N without;
- one ``robot.dynamics`` call.

Every figure is the median of ``--repeats`` timed blocks; the load average is printed
(the machine is shared: compare ratios measured in one run).

    python benchmarks/bench_env.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import controllers
import psp3_gym
from psp3_gym import _task

BASELINE = json.loads((Path(__file__).with_name("baseline.json")).read_text())


def median_seconds(fn, repeats: int) -> float:
    """Median wall time (s) of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def ctc_actions(steps: int = 4000) -> np.ndarray:
    """The forces of a CTC episode at alpha = 0.25 (seed 0)."""
    env = psp3_gym.PSP3Env(noise_level=0.25)
    ctc = controllers.make("ctc")
    obs, info = env.reset(seed=0)
    actions = []
    for _ in range(steps):
        action, _ = ctc.predict(obs, model=info["model"])
        actions.append(action)
        obs, _, _terminated, _truncated, info = env.step(action)
    return np.array(actions)


def single_env_step_us(actions: np.ndarray, repeats: int) -> float:
    env = gym.make("PSP3-v0", noise_level=0.25)

    def episode():
        env.reset(seed=0)
        for a in actions:
            env.step(a)

    return median_seconds(episode, repeats) / len(actions) * 1e6


def kernel_step_us(actions: np.ndarray, repeats: int) -> float:
    """The compiled task step alone (N = 1), on the same episode: what the env step costs without Python."""
    env = psp3_gym.PSP3Env(noise_level=0.25)
    env.reset(seed=0)
    sim, plant = env.sim, env.sim.plant_robot
    active, restart = np.ones(1, dtype=bool), np.zeros(1, dtype=bool)
    sim._advance(actions[:1], [env.np_random], active, restart)  # sets up the generator addresses
    args = (sim.plant_model, sim.tip, sim.step_index)
    state0, model0, tip0 = sim.state.copy(), sim.plant_model.copy(), sim.tip.copy()
    rows = [a[None].copy() for a in actions]

    def episode():
        sim.state[:], sim.plant_model[:], sim.tip[:], sim.step_index[:] = state0, model0, tip0, 0
        for a in rows:
            _task.advance(sim.state, *args, a, active, restart, sim._starts, plant.geometry, sim.bodies,
                          plant.limits, sim.robot.geometry, sim.robot.body, sim.mismatch, sim._reference, sim._task,
                          sim.substeps, sim._generators.addresses, sim.obs, sim.model, sim.tau, sim.rewards,
                          sim.tip_error, sim.ended)

    return median_seconds(episode, repeats) / len(actions) * 1e6


def vector_env_rate(num_envs: int, repeats: int, **kwargs) -> float:
    env = gym.make_vec("PSP3-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", noise_level=0.25,
                       **kwargs)
    env.reset(seed=0)
    actions = np.full((num_envs, 3), 87.0)
    steps = max(20, 20000 // num_envs)

    def run():
        for _ in range(steps):
            env.step(actions)

    return steps * num_envs / median_seconds(run, repeats)


def dynamics_time_us(repeats: int) -> float:
    robot = psp3_gym.PSP3Robot()
    q, dq = np.array([0.30, 0.33, 0.28]), np.array([0.1, -0.2, 0.05])

    def calls():
        for _ in range(2000):
            robot.dynamics(q, dq)

    return median_seconds(calls, repeats) / 2000 * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load average {load}; medians of {args.repeats}; "
          f"0.1.0 figures measured on this VM at load {BASELINE['load_average']}")
    actions = ctc_actions()
    step = single_env_step_us(actions, args.repeats)
    kernel = kernel_step_us(actions, args.repeats)
    old = BASELINE["single_env_steps_per_s"]
    print(f"single env, gym.make, CTC episode: {1e6 / step:9,.0f} steps/s ({step:.1f} us/step)   "
          f"0.1.0: {old:,} steps/s -> x{1e6 / step / old:.2f}")
    print(f"compiled task step alone (N=1):    {kernel:9.1f} us;  env step / kernel = {step / kernel:.2f} (goal <= 5)")
    rates = {}
    for n in (1, 64, 1024):
        rates[n] = vector_env_rate(n, args.repeats)
        old = BASELINE["vector_env_steps_per_s"][str(n)]
        print(f"vector env N={n:5d}: {rates[n]:11,.0f} env-steps/s   0.1.0: {old:,} -> x{rates[n] / old:.2f}")
    mismatch = vector_env_rate(1024, args.repeats, model_error=0.1)
    print(f"vector env N= 1024, model_error=0.1: {mismatch:11,.0f} env-steps/s = {mismatch / rates[1024]:.2f} "
          f"x the nominal plant (goal >= 0.80)")
    t = dynamics_time_us(args.repeats)
    print(f"robot.dynamics(q, dq), one state: {t:.2f} us   0.1.0: {BASELINE['dynamics_call_us']} us")


if __name__ == "__main__":
    main()
