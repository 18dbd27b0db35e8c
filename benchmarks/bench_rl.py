"""Reinforcement learning benchmarks: training throughput, and tracking trials of psp3-train.

Subcommands (results appended to ``benchmarks/results_rl.json``; every figure is stored
with the machine's load average, read before and after it):

- ``throughput``: env steps (1 ms) and policy steps per second of ``psp3-train``'s
  training loop (gradient updates included, no evaluations) for each algorithm at its
  default ``n_envs`` (or ``--n-envs``), median of ``--repeats`` short runs.
- ``trial``: train one configuration (``--set FIELD=VALUE`` for :class:`TrainSettings`,
  ``--hyperparams KEY=VALUE`` for the hyperparameter file) on ``--seeds`` training seeds,
  one after the other, then evaluate each policy through the evaluation harness's
  one-episode loop (``evaluate.runner.execute``: the 4 s ellipse at 1 ms, alpha = 0,
  harness seed 0): SAE (m), mean tip error (mm), whether it left the workspace, and the
  training wall time (each seed is stored as soon as it is done; ``--resume`` evaluates
  the seeds an interrupted trial trained without training them again). With no
  ``--set``/``--hyperparams`` it is the default ``psp3-train`` run.
- ``baselines``: the zoo's PD, PD with gravity compensation (``pd-g``) and CTC on the
  same episode, at alpha = 0 and 0.25.
- ``table``: the Markdown table of every trial (for docs/rl.md).

Run: python benchmarks/bench_rl.py throughput | trial --label NAME [...] | baselines | table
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
THROUGHPUT_STEPS = {"ppo": 400_000, "sac": 8_000, "td3": 8_000}
"""Policy steps of a throughput run (about 20-40 s each on 2 cores)."""


def load() -> list[float]:
    """The 1, 5 and 15 min load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def results() -> dict:
    return json.loads(RESULTS.read_text()) if RESULTS.exists() else {"throughput": [], "trials": [], "baselines": []}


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


def harness(controller: str, out: Path, noise: float = 0.0) -> dict:
    """The harness's record of ``controller`` on the 4 s ellipse, seed 0, at ``noise`` alpha."""
    record = execute(RunSpec.make(controller, None, noise, 0), out)
    if record["status"] != "ok":
        raise RuntimeError(f"evaluation of {controller} failed:\n{record['error']}")
    return {k: record[k] for k in ("sae", "mean_tip_error_mm", "max_tip_error_mm", "terminated", "steps")}


def store_trial(record: dict) -> None:
    """Put ``record`` in the results, replacing the seeds it has of an earlier record with its label."""
    data = results()
    earlier = next((t for t in data["trials"] if t["label"] == record["label"]), None)
    if earlier is None:
        data["trials"].append(record)
    else:
        seeds = {s["seed"]: s for s in earlier["seeds"]} | {s["seed"]: s for s in record["seeds"]}
        earlier.update(record, seeds=[seeds[k] for k in sorted(seeds)])
    RESULTS.write_text(json.dumps(data, indent=1) + "\n")


def trial(args) -> None:
    fields = parse_overrides(args.set)
    overrides = parse_overrides(args.hyperparams)
    out = Path(args.out) / args.label
    record = {"label": args.label, "note": args.note, "settings": fields, "hyperparams": overrides,
              "train_settings": TrainSettings(**fields).to_dict(),
              "resolved": resolve(TrainSettings(**fields).algo, overrides).to_dict(), "seeds": [],
              "time": time.strftime("%Y-%m-%d %H:%M")}
    for seed in (int(s) for s in args.seeds.split(",")):
        folder = out / f"s{seed}"
        settings = TrainSettings(seed=seed, hyperparams=overrides, **fields)
        before = load()
        if args.resume and (folder / "training.json").is_file():  # trained by an interrupted trial
            summary = json.loads((folder / "training.json").read_text())
            before = summary["load_average"]
        else:
            summary = train(settings, folder, force=True, progress=False)
        row = {"seed": seed, "wall_time_s": round(summary["wall_time_s"], 1),
               "env_steps_per_s": round(summary["env_steps_per_s"]), "policy_steps": summary["policy_steps"],
               "load_before": before, "load_after": summary["load_average"],
               "final": harness(f"rl:{folder}", out / "eval"), "best": harness(f"rl:{folder / 'best'}", out / "eval")}
        record["seeds"].append(row)
        store_trial(record)
        print(f"{args.label} seed {seed}: {row['wall_time_s']:.0f} s, final {row['final']['mean_tip_error_mm']:.2f} mm "
              f"(SAE {row['final']['sae']:.3f} m{', LEFT THE WORKSPACE' if row['final']['terminated'] else ''}), "
              f"best {row['best']['mean_tip_error_mm']:.2f} mm; load {before} -> {row['load_after']}", flush=True)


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
    p = sub.add_parser("trial")
    p.add_argument("--label", required=True)
    p.add_argument("--note", default="")
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="TrainSettings fields")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default="results/bench_rl")
    p.add_argument("--resume", action="store_true", help="evaluate, not retrain, the seeds already trained in --out")
    p.set_defaults(run=trial)
    p = sub.add_parser("baselines")
    p.add_argument("--out", default="results/bench_rl")
    p.set_defaults(run=baselines)
    p = sub.add_parser("table")
    p.set_defaults(run=table)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
