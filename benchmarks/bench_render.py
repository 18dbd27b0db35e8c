"""Rendering cost: a frame, the whole scene, the steps of an env that renders, human mode's clock.

- ``rgb_array`` frame (wall and this process's CPU time) at the default 640 x 480, with the
  tip history of 1 step and of a whole 4 s episode (4001 steps), with and without the side
  panels; beside it a full redraw of the same figure (what redrawing the axes costs a frame);
- ``PSP3Env.step`` with ``render_mode=None`` and with ``"rgb_array"`` but no ``render()`` call
  (what recording the history costs a step): their ratio;
- ``human`` mode on a non-interactive backend (Agg): wall time of a 4 s episode and its frames.

Every figure is the median of ``--repeats`` timed blocks; the load average is printed (the
machine is shared: compare ratios measured in one run). ``--steps-only`` times only the env
steps (run it with ``PYTHONPATH`` at another checkout to compare the ``None`` path).

    python benchmarks/bench_render.py [--repeats 7] [--steps-only]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from psp3_gym.env import PSP3Env
from psp3_gym.rendering import Renderer


def median_seconds(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median time (s) of ``fn()`` on ``clock`` (wall; ``time.process_time``: this process's CPU)
    over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = clock()
        fn()
        times.append(clock() - start)
    return float(np.median(times))


def gravity_pd(env: PSP3Env, obs: np.ndarray) -> np.ndarray:
    """PD with gravity compensation on the exact nominal model."""
    q, dq, q_ref, dq_ref = obs[0:3], obs[3:6], obs[6:9], obs[9:12]
    return env.robot.dynamics(q, dq)[2] + 400 * (q_ref - q) + 40 * (dq_ref - dq)


def episode(env: PSP3Env, steps: int | None = None) -> int:
    """Run gravity PD in ``env`` from ``reset(seed=0)`` for ``steps`` steps (None: to the end)."""
    obs, _ = env.reset(seed=0)
    count, ended = 0, False
    while not ended and (steps is None or count < steps):
        obs, _, terminated, truncated, _ = env.step(gravity_pd(env, obs))
        count, ended = count + 1, terminated or truncated
    return count


def frame_ms(history: int, overlay: bool, repeats: int) -> dict:
    """Median blitted frame and full redraw of the default-size figure, wall and CPU ms, after
    ``history`` - 1 steps."""
    env = PSP3Env()
    renderer = Renderer(env.robot, env.sim.trajectory.tip, overlay=overlay)
    obs, info = env.reset(seed=0)
    renderer.record(info["tip"], info["tip_error"])
    for _ in range(history - 1):
        obs, _, _, _, info = env.step(gravity_pd(env, obs))
        renderer.record(info["tip"], info["tip_error"], info["tau"])
    q, tip = obs[0:3], info["tip"]
    times = {}
    for clock, name in ((time.perf_counter, "wall"), (time.process_time, "cpu")):
        frame = median_seconds(lambda: [renderer.draw(q, tip) for _ in range(10)], repeats, clock) / 10
        full = median_seconds(renderer.figure.canvas.draw, repeats, clock)
        times.update({f"frame_ms_{name}": 1e3 * frame, f"full_redraw_ms_{name}": 1e3 * full,
                      f"full_over_frame_{name}": full / frame})
    return times


def step_us(render_mode: str | None, repeats: int) -> float:
    """Median CPU time of an env step (with its gravity-PD action), us, over 1000-step blocks."""
    env = PSP3Env(render_mode=render_mode)
    return 1e6 * median_seconds(lambda: episode(env, 1000), repeats, time.process_time) / 1000


def human_episode(repeats: int) -> dict:
    """Wall time of a 4 s episode in ``human`` mode on Agg, and its drawn frames."""
    import matplotlib
    matplotlib.use("Agg")
    env = PSP3Env(render_mode="human")
    episode(env, 1)  # builds the figure
    drawn = []
    draw = env._renderer.draw
    env._renderer.draw = lambda q, tip: drawn.append(1) or draw(q, tip)
    walls = []
    for _ in range(repeats):
        drawn.clear()
        start = time.perf_counter()
        steps = episode(env)
        walls.append(time.perf_counter() - start)
    env.close()
    return {"simulated_s": steps * env.sim.dt, "wall_s": float(np.median(walls)), "frames": len(drawn)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps-only", action="store_true", help="time only the env steps")
    args = parser.parse_args()
    out: dict = {"load_before": os.getloadavg()}
    out["step_us_none"] = step_us(None, args.repeats)
    if not args.steps_only:
        out["step_us_rgb_array_no_render"] = step_us("rgb_array", args.repeats)
        out["step_us_none"] = float(np.median([out["step_us_none"], step_us(None, args.repeats)]))  # both sides
        out["recording_ratio"] = out["step_us_rgb_array_no_render"] / out["step_us_none"]
        for history in (1, 4001):
            for overlay in (True, False):
                out[f"history{history}_{'panels' if overlay else 'robot'}"] = frame_ms(history, overlay, args.repeats)
        out["human_4s_episode"] = human_episode(max(1, args.repeats // 3))
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
