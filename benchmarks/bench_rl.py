"""Reinforcement learning on a wall-time budget: SAC, and SAC as a residual on a zoo controller.

For each run: measure the training throughput on a short calibration run, train for the
number of policy steps that fits ``--budget`` minutes, then evaluate the trained
``rl:PATH`` controller (and its residual base, for reference) through the evaluation
harness's episode loop (``evaluate.runner.execute``: 1 ms env, full 4 s ellipse) at
alpha = 0 and 0.25 over ``--seeds`` seeds. Reports the policy steps, the wall time, the
throughput in env steps (1 ms) per second, the share of the training time spent inside
the env's ``step``/``reset`` and the tip SAE (m, sum over the 4000 steps of ``tip_error``).

Run: python benchmarks/bench_rl.py [--budget 12] [--residual pd] [--out results/bench_rl]
(about 2 x budget + 3 minutes; results also in OUT/bench_rl.json). The SAE of an episode
that leaves the workspace covers its steps up to then only: see ``terminated`` and ``steps_mean``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from controllers.rl.settings import TrainSettings
from controllers.rl.train import train
from evaluate.runner import RunSpec, execute

CALIBRATION_STEPS = 1500
"""Policy steps of the throughput calibration run (all but the first 100 with a gradient step)."""


def calibrate(settings: TrainSettings, out: Path) -> float:
    """Policy steps per second of ``settings``' training (gradient updates from step 100 on)."""
    calib = dataclasses.replace(settings, hyperparams={"n_timesteps": CALIBRATION_STEPS, "learning_starts": 100})
    return train(calib, out, eval_freq=0, progress=False)["policy_steps_per_s"]


def evaluate_sae(controller: str, noises: list[float], seeds: list[int], out: Path) -> dict[str, dict]:
    """Mean, min and max tip SAE (m) of ``controller`` over ``seeds`` at each noise level."""
    results = {}
    for noise in noises:
        records = [execute(RunSpec(controller=controller, method="max" if controller.endswith("fctc") else None,
                                   noise=noise, seed=seed), out) for seed in seeds]
        failed = [r["error"] for r in records if r["status"] != "ok"]
        if failed:
            raise RuntimeError(f"evaluation of {controller} failed:\n{failed[0]}")
        sae = [r["sae"] for r in records]
        results[f"{noise:g}"] = {"sae_mean": float(np.mean(sae)), "sae_min": float(np.min(sae)),
                                 "sae_max": float(np.max(sae)), "terminated": sum(r["terminated"] for r in records),
                                 "steps_mean": float(np.mean([r["steps"] for r in records])),
                                 "step_time_median_ms": float(np.median([r["step_time_median_ms"] for r in records]))}
    return results


def bench(settings: TrainSettings, budget_s: float, out: Path, noises: list[float], seeds: list[int]) -> dict:
    """Calibrate, train for ``budget_s`` seconds' worth of steps, evaluate; the run's record."""
    rate = calibrate(settings, out / "calibration")
    steps = max(1000, int(rate * budget_s) // 1000 * 1000)
    print(f"{settings.tag}: {rate:.0f} policy steps/s in calibration -> {steps} steps", flush=True)
    run = dataclasses.replace(settings, hyperparams={"n_timesteps": steps})
    folder = out / run.tag
    summary = train(run, folder, eval_freq=steps // 10, progress=False)
    record = {"settings": run.to_dict(), "folder": str(folder), "calibration_policy_steps_per_s": rate,
              **summary, "sae": evaluate_sae(f"rl:{folder}", noises, seeds, out / "eval")}
    if (folder / "best").is_dir():
        record["best_sae"] = evaluate_sae(f"rl:{folder / 'best'}", noises, seeds, out / "eval")
    if settings.residual:
        record["base_sae"] = evaluate_sae(settings.residual, noises, seeds, out / "eval")
    return record


def _sae_cells(sae: dict[str, dict], noises: list[float]) -> str:
    """``mean SAE`` per noise level, with the crashed episodes and their mean length if any."""
    cells = []
    for a in noises:
        cell = sae[f"{a:g}"]
        crash = f" ({cell['terminated']} crashed, {cell['steps_mean']:.0f} st)" if cell["terminated"] else ""
        cells.append(f"{cell['sae_mean']:.3f}{crash}".ljust(26))
    return "  ".join(cells)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=12.0, help="training minutes per run (default: %(default)s)")
    parser.add_argument("--residual", default="pd", help="base of the residual run, or 'none' (default: %(default)s)")
    parser.add_argument("--noise", type=float, default=0.25, help="training noise alpha (default: %(default)s)")
    parser.add_argument("--termination-penalty", type=float, default=TrainSettings.termination_penalty,
                        help="TrainSettings.termination_penalty (default: %(default)s)")
    parser.add_argument("--skip-pure", action="store_true", help="only the residual run")
    parser.add_argument("--seeds", type=int, default=3, help="evaluation seeds per noise level (default: %(default)s)")
    parser.add_argument("--out", default="results/bench_rl", help="output folder (default: %(default)s)")
    args = parser.parse_args()
    out = Path(args.out)
    noises, seeds = [0.0, 0.25], list(range(args.seeds))
    common = {"noise": args.noise, "termination_penalty": args.termination_penalty}
    runs = [] if args.skip_pure else [TrainSettings(**common)]
    if args.residual != "none":
        runs.append(TrainSettings(residual=args.residual, **common))
    start = time.perf_counter()
    records = []
    for settings in runs:
        records.append(bench(settings, 60 * args.budget, out, noises, seeds))
        (out / "bench_rl.json").write_text(json.dumps(records, indent=2))
    print(f"\n{'run':<28} {'policy steps':>12} {'wall s':>8} {'env steps/s':>11} {'env share':>9}  "
          + "  ".join(f"{'SAE a=' + f'{a:g}':<26}" for a in noises))
    for r in records:
        print(f"{Path(r['folder']).name:<28} {r['policy_steps']:>12} {r['wall_time_s']:>8.0f} "
              f"{r['env_steps_per_s']:>11.0f} {100 * r['env_share']:>8.1f}%  " + _sae_cells(r["sae"], noises))
        for key, label in (("best_sae", "best periodic evaluation"), ("base_sae", f"base {r['settings']['residual']}")):
            if key in r:
                print(f"{'  ' + label:<74}" + _sae_cells(r[key], noises))
    print(f"total {time.perf_counter() - start:.0f} s; results in {out / 'bench_rl.json'}")


if __name__ == "__main__":
    main()
