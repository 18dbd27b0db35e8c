"""What the identified fuzzy CTC achieves (issue 16's closing note), measured on held-out episodes.

Every controller is evaluated on the ellipse, env seed ``s`` (an evaluation seed); the
logs it is identified from come from :func:`controllers.identification.excitation_logs`:
random smooth paths (22 mm) with their own env and path seeds (10000 + 100 s' + j), so no
evaluation episode is training data. Parts:

* ``plants``: T1 and IT2 identified from 64 s of logs of the nominal plant, beta = 0.2
  (the plant seed ``s`` draws) and a 2 kg payload, beside the formula fit (``it2-fctc``,
  ``max``) and the CTC; alpha = 0.
* ``noise``: Eq. 17 noise of level 0.25 on the logged forces, 20 noise seeds, one set of
  64 s logs of the nominal plant: IT2 vs T1 SAE per seed, Eq. 18 with a 95 % interval.
* ``ridge``: the T1 SAE at fixed ridges (30 to 1e5 samples) beside the cross-validated one and
  the ridge it chose, on the three plants (how much to trust the nominal prior).
* ``seconds``: SAE against logged seconds 1, 4, 16, 64 (IT2 and T1, nominal plant and 2 kg
  payload; the first seconds of the 64 s logs; bootstrap blocks of min(1, seconds / 4) s so
  that 1 s still has 4 blocks), written to ``docs/figures/identification-seconds.png``.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_identification.py [--seeds 3] [--out results/identification.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

from controllers.classic import CTCController
from controllers.fuzzy_ctc import FuzzyCTC
from controllers.identification import Log, excitation_logs
from evaluate.runner import RunSpec, episode_plant
from evaluate.stats import interval
from psp3_gym.env import PSP3Env

SECONDS = (1.0, 4.0, 16.0, 64.0)


def sae(controller, seed: int, **env_kwargs) -> float:
    """SAE (m) of one ellipse episode from ``reset(seed=seed)``."""
    env = PSP3Env(**env_kwargs)
    obs, info = env.reset(seed=seed)
    controller.reset()
    total, done = 0.0, False
    while not done:
        action, _ = controller.predict(obs, model=info["model"] if controller.uses_model else None)
        obs, _, terminated, truncated, info = env.step(action)
        total += info["tip_error"]
        done = terminated or truncated
    return float(total)


def identified(type2: bool, logs, noise: float = 0.0, seed: int = 0, block: float = 1.0) -> tuple[FuzzyCTC, dict]:
    """The fuzzy CTC identified as ``it2-fctc-id`` / ``t1-fctc-id`` would be (cross-validated ridge, 100 replicates)."""
    ctrl = FuzzyCTC(type2=type2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = ctrl.identify(list(logs), noise, seed, block=block)
    return ctrl, {"summary": report.summary(), "pd": report.positive_definite,
                  "warnings": sorted({str(w.message)[:80] for w in caught})}


def first_seconds(logs, seconds: float) -> list[Log]:
    """The first ``seconds`` of the logs, in order."""
    out, left = [], seconds
    for log in logs:
        n = min(log.t.shape[0], round(left / log.dt))
        if n <= 0:
            break
        out.append(Log(log.t[:n], log.q[:n], log.dq[:n], log.tau[:n]))
        left -= n * log.dt
    return out


def plants(seeds: int) -> list[dict]:
    rows = []
    for label, fields in (("nominal", {}), ("beta0.2", {"model_error": 0.2}), ("payload2", {"payload": 2.0})):
        for s in range(seeds):
            spec = RunSpec.make("it2-fctc-id", None, 0.0, s, **fields)
            plant = episode_plant(spec)  # the plant the evaluation episode of seed s runs on
            env = spec.env_kwargs()
            logs = excitation_logs(s, 64.0, **plant)
            row = {"plant": label, "seed": s}
            for type2 in (False, True):
                ctrl, note = identified(type2, logs)
                row["it2-id" if type2 else "t1-id"] = sae(ctrl, s, **env)
                row[("it2" if type2 else "t1") + "-id-report"] = note
            formula = FuzzyCTC(type2=True)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                formula.fit()
            row["it2-formula"] = sae(formula, s, **env)
            row["ctc"] = sae(CTCController(), s, **env)
            print(json.dumps({k: v for k, v in row.items() if not k.endswith("report")}), flush=True)
            rows.append(row)
    return rows


RIDGES = (30.0, 300.0, 1000.0, 3000.0, 10000.0, 1e5)


def ridges(seeds: int) -> list[dict]:
    rows = []
    for label, fields in (("nominal", {}), ("beta0.2", {"model_error": 0.2}), ("payload2", {"payload": 2.0})):
        for s in range(seeds):
            spec = RunSpec.make("t1-fctc-id", None, 0.0, s, **fields)
            logs = excitation_logs(s, 64.0, **episode_plant(spec))
            row = {"plant": label, "seed": s}
            for ridge in (*RIDGES, "cv"):
                ctrl = FuzzyCTC(type2=False)
                report = ctrl.identify(list(logs), ridge=ridge)
                row[str(ridge)] = sae(ctrl, s, **spec.env_kwargs())
                if ridge == "cv":
                    row["cv_ridge"] = report.ridge
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def noise(seeds: int = 20, level: float = 0.25) -> dict:
    logs = excitation_logs(0, 64.0)
    t1, it2, perf = [], [], []
    for s in range(seeds):
        a = sae(identified(False, logs, level, s)[0], s)
        b = sae(identified(True, logs, level, s)[0], s)
        t1.append(a)
        it2.append(b)
        perf.append(100 * (a - b) / a)
        print(json.dumps({"noise_seed": s, "t1": a, "it2": b}), flush=True)
    return {"level": level, "t1": interval(t1), "it2": interval(it2), "eq18_percent": interval(perf),
            "t1_runs": t1, "it2_runs": it2}


def seconds_curve(seeds: int, figure: Path) -> list[dict]:
    rows = []
    for label, fields in (("nominal", {}), ("payload2", {"payload": 2.0})):
        for s in range(seeds):
            spec = RunSpec.make("it2-fctc-id", None, 0.0, s, **fields)
            logs = excitation_logs(s, 64.0, **episode_plant(spec))
            for seconds in SECONDS:
                part = first_seconds(logs, seconds)
                row = {"plant": label, "seed": s, "seconds": seconds}
                for type2 in (False, True):
                    try:
                        ctrl, note = identified(type2, part, block=min(1.0, seconds / 4))
                        row["it2" if type2 else "t1"] = sae(ctrl, s, **spec.env_kwargs())
                        row[("it2" if type2 else "t1") + "_pd"] = note["pd"]
                    except ValueError as exc:  # e.g. too few blocks for the bootstrap
                        row["it2" if type2 else "t1"] = None
                        row["error"] = str(exc)[:120]
                print(json.dumps(row), flush=True)
                rows.append(row)
    _plot(rows, figure)
    return rows


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for plant, style in (("nominal", "-"), ("payload2", "--")):
        for kind, colour in (("t1", "tab:blue"), ("it2", "tab:red")):
            xs, ys = [], []
            for seconds in SECONDS:
                vals = [r[kind] for r in rows if r["plant"] == plant and r["seconds"] == seconds and r[kind] is not None]
                if vals:
                    xs.append(seconds)
                    ys.append(np.median(vals))
            ax.plot(xs, ys, style, marker="o", color=colour, label=f"{kind.upper()} identified, {plant}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(SECONDS, [f"{s:g}" for s in SECONDS])
    ax.set_xlabel("logged seconds (random paths, held out from the ellipse)")
    ax.set_ylabel("SAE on the ellipse (m), median over seeds")
    ax.set_title("Identified fuzzy CTC: data needed")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="evaluation seeds of plants and seconds (3)")
    parser.add_argument("--noise-seeds", type=int, default=20, help="noise seeds of the noisy-log comparison (20)")
    parser.add_argument("--parts", default="plants,noise,ridge,seconds")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/identification-seconds.png"))
    parser.add_argument("--out", type=Path, default=Path("results/identification.json"))
    args = parser.parse_args(argv)
    started = time.time()
    results = {"load": open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else None}
    parts = args.parts.split(",")
    if "plants" in parts:
        results["plants"] = plants(args.seeds)
    if "noise" in parts:
        results["noise"] = noise(args.noise_seeds)
    if "ridge" in parts:
        results["ridge"] = ridges(args.seeds)
    if "seconds" in parts:
        results["seconds"] = seconds_curve(args.seeds, args.figure)
    results["wall_s"] = time.time() - started
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=str))
    print(f"wrote {args.out} in {results['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


