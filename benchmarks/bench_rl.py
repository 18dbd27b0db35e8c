"""Reinforcement learning benchmarks: training throughput, and algorithms at one wall-clock budget.

Subcommands (results appended to ``benchmarks/results_rl.json``; every figure is stored
with the machine's load average, read before and after it):

- ``throughput``: env steps (1 ms) and policy steps per second of ``psp3-train``'s
  training loop (gradient updates included, no evaluations) for each algorithm at its
  default ``n_envs`` (or ``--n-envs``), median of ``--repeats`` short runs.
- ``compare``: each of ``--runs`` (an algorithm at its default hyperparameters, optionally
  with ``@KEY=VALUE`` overrides) trained for the same wall-clock ``--budget`` on the default
  task, then evaluated through the evaluation harness's one-episode loop
  (``evaluate.runner.execute``, 1 ms, alpha = 0, harness seed 0) on the 4 s ellipse and the
  figure-eight (held-out paths of the default task, which trains on drawn paths): SAE (m), mean tip error
  (mm), whether it left the workspace, policy and env steps, env steps/s.
  Hyperparameter search is ``psp3-train tune`` (Optuna); the hand-run trials of 0.2.0 are
  kept in the results file and listed by ``table``.
- ``baselines``: the zoo's PD, PD with gravity compensation (``pd-g``) and CTC on the
  same episode, at alpha = 0 and 0.25.
- ``table``: the Markdown tables of the hand-run trials of 0.2.0 and of the ``compare`` runs (for docs/rl.md).

Run: python benchmarks/bench_rl.py throughput | compare [--runs ...] [--budget S] | baselines | table
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from controllers.rl.hyperparams import parse_overrides, resolve
from controllers.rl.settings import TrainSettings
from controllers.rl.train import train
from evaluate.runner import RunSpec, execute

RESULTS = Path(__file__).with_name("results_rl.json")
THROUGHPUT_STEPS = {"ppo": 400_000, "sac": 8_000, "td3": 8_000, "recurrent-ppo": 100_000, "tqc": 8_000, "crossq": 8_000}
"""Policy steps of a throughput run (about 20-40 s each on 2 cores)."""


def load() -> list[float]:
    """The 1, 5 and 15 min load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def results() -> dict:
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    return {"throughput": [], "trials": [], "baselines": [], "compare": [], "studies": []} | data


def store(section: str, record: dict) -> None:
    data = results()
    data[section].append(record)
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")


def throughput(args) -> None:
    overrides = parse_overrides(args.hyperparams)
    for algo in args.algos.split(","):
        n_envs = args.n_envs or resolve(algo).n_envs
        runs = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as out:
                hp = {**overrides, "n_timesteps": THROUGHPUT_STEPS[algo], "n_envs": n_envs}
                before = load()
                summary = train(TrainSettings(algo=algo, hyperparams=hp), Path(out) / "run", eval_freq=0,
                                progress=False)
                runs.append({k: summary[k] for k in ("env_steps_per_s", "policy_steps_per_s", "env_share",
                                                     "train_time_s")} | {"load_before": before, "load_after": load()})
        record = {"algo": algo, "n_envs": n_envs, "hyperparams": overrides, "policy_steps": THROUGHPUT_STEPS[algo],
                  "hold": TrainSettings().hold, "runs": runs,
                  "env_steps_per_s_median": statistics.median(r["env_steps_per_s"] for r in runs),
                  "policy_steps_per_s_median": statistics.median(r["policy_steps_per_s"] for r in runs),
                  "time": time.strftime("%Y-%m-%d %H:%M")}
        store("throughput", record)
        print(f"{algo} n_envs={n_envs} {args.hyperparams}: {record['env_steps_per_s_median']:.0f} env steps/s, "
              f"{record['policy_steps_per_s_median']:.0f} policy steps/s (median of {args.repeats}; "
              f"env share {statistics.median(r['env_share'] for r in runs):.2f}; "
              f"load {runs[0]['load_before']} -> {runs[-1]['load_after']})", flush=True)


def harness(controller: str, out: Path, noise: float = 0.0, reference: str = "ellipse") -> dict:
    """The harness's record of ``controller`` on the 4 s ``reference``, seed 0, at ``noise`` alpha."""
    record = execute(RunSpec.make(controller, None, noise, 0, reference=reference), out)
    if record["status"] != "ok":
        raise RuntimeError(f"evaluation of {controller} failed:\n{record['error']}")
    return {k: record[k] for k in ("sae", "mean_tip_error_mm", "max_tip_error_mm", "terminated", "steps")}


def compare(args) -> None:
    """Each algorithm at its default hyperparameters for the same wall-clock budget on the default task."""
    out = Path(args.out) / "compare"
    for run in args.runs.split(","):
        algo, *items = run.split("@")
        overrides = parse_overrides(items)
        folder = out / f"{run.replace('@', '-').replace('=', '')}-s{args.seed}"
        settings = TrainSettings(algo=algo, seed=args.seed, hyperparams={**overrides, "n_timesteps": 10**9})
        before = load()
        summary = train(settings, folder, force=True, eval_freq=0, progress=False, max_time=args.budget)
        record = {"run": run, "algo": algo, "seed": args.seed, "budget_s": args.budget,
                  "time": time.strftime("%Y-%m-%d %H:%M"),
                  "hyperparams": resolve(algo, overrides).to_dict() | {"n_timesteps": summary["policy_steps"]},
                  **{k: summary[k] for k in ("policy_steps", "env_steps", "wall_time_s", "env_steps_per_s",
                                             "policy_steps_per_s", "n_envs")},
                  "load_before": before, "load_after": load(),
                  "ellipse": harness(f"rl:{folder}", out / "eval"),
                  "figure-eight": harness(f"rl:{folder}", out / "eval", reference="figure-eight")}
        store("compare", record)
        print(f"{run}: {record['policy_steps']} policy steps in {record['wall_time_s']:.0f} s "
              f"({record['env_steps_per_s']:.0f} env steps/s), ellipse {record['ellipse']['mean_tip_error_mm']:.2f} mm"
              f"{' LEFT THE WORKSPACE' if record['ellipse']['terminated'] else ''}, figure-eight "
              f"{record['figure-eight']['mean_tip_error_mm']:.2f} mm"
              f"{' LEFT THE WORKSPACE' if record['figure-eight']['terminated'] else ''}; load {before} -> "
              f"{record['load_after']}", flush=True)


def baselines(args) -> None:
    out = Path(args.out) / "baselines"
    record = {f"{name} a{noise:g}": harness(name, out, noise) for name in ("pd", "pd-g", "ctc") for noise in (0.0, 0.25)}
    for name, r in record.items():
        print(f"{name}: SAE {r['sae']:.4f} m, mean tip error {r['mean_tip_error_mm']:.3f} mm")
    store("baselines", {**record, "time": time.strftime("%Y-%m-%d %H:%M"), "load": load()})


def configuration(trial: dict) -> str:
    """The settings that were tuned, as the run used them."""
    s, h = trial["train_settings"], trial["resolved"]
    net = h.get("policy_kwargs", {})
    parts = [s["algo"].upper(), f"{1e3 * s['control_period']:g} ms", f"lr {h['learning_rate']:g}",
             f"net {'x'.join(map(str, net.get('net_arch', [])))}", f"{h['n_envs']} envs"]
    if s["algo"] == "ppo":
        parts += [f"{h['n_epochs']} epochs", f"batch {h['batch_size']}", f"log std {net.get('log_std_init', 0):g}"]
    else:
        parts += [f"batch {h['batch_size']}", f"{h['gradient_steps']} gradient steps"]
    parts.append(f"gamma {h['gamma']:g}")
    if s["residual"]:
        parts.append(f"residual {s['residual']}")
    return ", ".join(parts)


def table(args) -> None:
    print("| trial | configuration | policy steps | per seed: mean tip error mm (SAE m) | left the workspace "
          "| wall time s | load (1 min) |")
    print("|---|---|---|---|---|---|---|")
    for t in results()["trials"]:
        seeds = t["seeds"]
        cells = " / ".join(f"{s['final']['mean_tip_error_mm']:.2f} ({s['final']['sae']:.2f})" for s in seeds)
        crashed = sum(s["final"]["terminated"] for s in seeds)
        walls = sorted({round(min(s["wall_time_s"] for s in seeds)), round(max(s["wall_time_s"] for s in seeds))})
        loads = sorted({min(s["load_before"][0] for s in seeds), max(s["load_after"][0] for s in seeds)})
        print(f"| {t['label']} | {configuration(t)} | {t['resolved']['n_timesteps'] / 1e6:g} M | {cells} "
              f"| {crashed} of {len(seeds)} | {'-'.join(map(str, walls))} | {'-'.join(f'{x:.1f}' for x in loads)} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("throughput")
    p.add_argument("--algos", default="ppo,sac,td3")
    p.add_argument("--n-envs", type=int, default=None, help="default: each algorithm's")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.set_defaults(run=throughput)
    p = sub.add_parser("compare")
    p.add_argument("--runs", default="ppo,recurrent-ppo,tqc,crossq",
                   help="algorithms, each optionally with @KEY=VALUE hyperparameter overrides (tqc@gradient_steps=4)")
    p.add_argument("--budget", type=float, default=180.0, help="wall-clock seconds of training per algorithm")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/bench_rl")
    p.set_defaults(run=compare)
    p = sub.add_parser("baselines")
    p.add_argument("--out", default="results/bench_rl")
    p.set_defaults(run=baselines)
    p = sub.add_parser("table")
    p.set_defaults(run=table)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
