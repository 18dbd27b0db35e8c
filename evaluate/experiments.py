"""The paper's experiments (Table 2, Fig. 12, Table 3, Figs. 9-10, Fig. 11) as sets of runs.

An experiment plans its runs (:class:`Job`), :func:`run` executes every planned run not
already stored in the output folder (in parallel through ``joblib``; runs measured for
Table 3 alone, in this process) and then each experiment summarises its runs into
aggregates and figures. ``joblib.Parallel`` is called without a backend, so a
``joblib.parallel_config(backend="dask")`` (or ``"ray"``) around :func:`run` sends the
runs to that cluster; the output folder must then be on a filesystem the workers share.
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from controllers.fuzzy_ctc import FuzzyCTC
from controllers.rule_learning import SIGMA_PER_SUBDOMAIN
from evaluate import plots, report, storage
from evaluate.runner import FUZZY, RunSpec, execute, fuzzy_controller
from evaluate.stats import aggregate, performance_by_seed

SCHEMA = "psp3-eval-results/1"
PAPER_CONTROLLERS = ("pd", "ctc", "t1-fctc", "it2-fctc")
SWEEP_NOISE = tuple(round(0.05 * i, 2) for i in range(11))
"""alpha = 0, 0.05, ..., 0.5 (paper Fig. 12)."""
BUDGET_MS = 2.0
"""The paper's real-time budget per control step, ms."""
SURFACE_ELEMENTS = {"m31": 6, "g31": 20}
"""Fig. 11's model elements and their index among the 21 approximator outputs."""
SURFACE_POINTS = 41
"""Grid points per axis of a control surface."""


@dataclass(frozen=True)
class Settings:
    """What an experiment runs: controllers, rule-learning methods of the fuzzy ones,
    noise levels (alpha), seeds, the reference and its length (s; None: its own)."""

    controllers: tuple[str, ...] = PAPER_CONTROLLERS
    methods: tuple[str, ...] = ("max", "mean")
    noise: tuple[float, ...] = (0.0, 0.25)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    reference: str = "ellipse"
    duration: float | None = None

    def specs(self, timing: bool = False) -> list[RunSpec]:
        """Every (controller, method, noise, seed) run; fuzzy controllers once per method."""
        return [RunSpec(name, method, noise, seed, self.reference, self.duration, timing)
                for name in self.controllers for method in (self.methods if name in FUZZY else (None,))
                for noise in self.noise for seed in self.seeds]


class Job(NamedTuple):
    """A run to have, and whether its tip path must be stored too."""

    spec: RunSpec
    trace: bool = False


class Experiment(NamedTuple):
    """Default controllers and noise levels, how many of the seeds it uses (None: all),
    the planned runs, and the summary of their records."""

    controllers: tuple[str, ...]
    noise: tuple[float, ...]
    max_seeds: int | None
    plan: Callable[[Settings], list[Job]]
    summarize: Callable[[Settings, list[dict], Path], dict]


def execute_jobs(jobs: Sequence[Job], out: Path, n_jobs: int | None = -1, desc: str = "runs") -> dict[str, dict]:
    """Records of ``jobs`` by key. Stored successful runs are reused; the others run
    (``n_jobs == 1``: one after another in this process, else ``joblib.Parallel``) and
    each is stored as soon as it finishes."""
    records, todo = {}, []
    for job in jobs:
        record = storage.load_run(out, job.spec.key)
        if record is not None and (not job.trace or storage.trace_path(out, job.spec.key).exists()):
            records[job.spec.key] = record
        else:
            todo.append(job)
    if todo:
        if n_jobs == 1:
            results = (execute(job.spec, out, job.trace) for job in todo)
        else:
            results = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(execute)(job.spec, out, job.trace) for job in todo)
        for record in tqdm(results, total=len(todo), desc=desc, unit="run"):
            storage.write_json(storage.run_path(out, record["key"]), record)
            records[record["key"]] = record
    return {job.spec.key: records[job.spec.key] for job in jobs}


# ---------------------------------------------------------------------------- experiments

def _all_runs(settings: Settings) -> list[Job]:
    return [Job(spec) for spec in settings.specs()]


def _tables(settings: Settings, records: list[dict], out: Path) -> dict:
    return {"runs": [r["key"] for r in records], "aggregates": aggregate(records),
            "performance": performance_by_seed(records)}


def _sweep(settings: Settings, records: list[dict], out: Path) -> dict:
    summary = _tables(settings, records, out)
    plots.plot_sweep(out / "sweep.png", summary["aggregates"], summary["performance"])
    return {**summary, "figures": ["sweep.png"]}


def _timing_runs(settings: Settings) -> list[Job]:
    return [Job(spec) for spec in settings.specs(timing=True)]


def _timing(settings: Settings, records: list[dict], out: Path) -> dict:
    return {"runs": [r["key"] for r in records], "aggregates": aggregate(records), "budget_ms": BUDGET_MS}


def _path_runs(settings: Settings) -> list[Job]:
    return [Job(spec, trace=True) for spec in settings.specs()]


def _paths(settings: Settings, records: list[dict], out: Path) -> dict:
    figures = []
    for noise in settings.noise:
        for method in settings.methods if any(c in FUZZY for c in settings.controllers) else (None,):
            traces = {}
            for r in records:
                trace = storage.load_trace(out, r["key"]) if r["status"] == "ok" else None
                if r["noise"] == noise and r["method"] in (None, method) and trace is not None:
                    traces[r["controller"] + (f" ({method})" if r["method"] else "")] = trace
            name = f"paths-a{noise:g}" + (f"-{method}" if method else "") + ".png"
            plots.plot_paths(out / name, traces, f"Followed paths, alpha = {noise:g}, seed {settings.seeds[0]}")
            figures.append(name)
    return {"runs": [r["key"] for r in records], "figures": figures}


def control_surface(ctrl: FuzzyCTC, index: int, points: int = SURFACE_POINTS):
    """Output ``index`` of ``ctrl``'s approximators over its training domain of
    ``(q1-q2, q1-q3)`` with zero velocities: grids ``x, y`` (m) and the lower, midpoint
    and upper values (points, points) in the element's unit. The domain is the observed
    range the rule learning split into sub-domains of length ``sigma / SIGMA_PER_SUBDOMAIN``."""
    grid = ctrl.system.grid
    half = grid.sigmas[:2, 0] / SIGMA_PER_SUBDOMAIN / 2
    lo, hi = grid.means[:2, 0] - half, grid.means[:2, -1] + half
    x, y = np.meshgrid(np.linspace(lo[0], hi[0], points), np.linspace(lo[1], hi[1], points))
    obs = np.zeros((x.size, 15))
    obs[:, 0] = 0.30
    obs[:, 1], obs[:, 2] = 0.30 - x.ravel(), 0.30 - y.ravel()
    lower, upper = ctrl.model_intervals(obs)
    lower, upper = lower[:, index].reshape(x.shape), upper[:, index].reshape(x.shape)
    return x, y, lower, 0.5 * (lower + upper), upper


def roughness(z: np.ndarray) -> float:
    """RMS of the second differences of a surface along both grid axes, in its unit."""
    return float(np.sqrt(np.mean(np.concatenate([np.diff(z, 2, axis=0).ravel(), np.diff(z, 2, axis=1).ravel()]) ** 2)))


def _surfaces(settings: Settings, records: list[dict], out: Path) -> dict:
    noise, seed = settings.noise[0], settings.seeds[0]
    entries, figures = [], []
    for method in settings.methods:
        surfaces = {}
        for name in FUZZY:
            try:
                ctrl, _ = fuzzy_controller(RunSpec(name, method, noise, seed, settings.reference, settings.duration),
                                           out)
            except Exception as exc:  # recorded; the other surfaces and the results are kept
                entries.append({"controller": name, "method": method, "error": repr(exc)})
                continue
            for element, index in SURFACE_ELEMENTS.items():
                x, y, lower, mid, upper = control_surface(ctrl, index)
                surfaces[name, element] = (x, y, mid)
                entries.append({"controller": name, "method": method, "element": element, "index": index,
                                "min": float(mid.min()), "max": float(mid.max()), "roughness": roughness(mid),
                                "mean_width": float(np.mean(upper - lower)), "error": None})
        name = f"surfaces-{method}.png"
        plots.plot_surfaces(out / name, surfaces, f"Control surfaces, alpha = {noise:g}, {method} rules, seed {seed}")
        figures.append(name)
    return {"noise": noise, "seed": seed, "points": SURFACE_POINTS, "surfaces": entries, "figures": figures}


EXPERIMENTS: dict[str, Experiment] = {
    "table2": Experiment(PAPER_CONTROLLERS, (0.0, 0.25), None, _all_runs, _tables),
    "sweep": Experiment(("ctc", "t1-fctc", "it2-fctc"), SWEEP_NOISE, None, _all_runs, _sweep),
    "timing": Experiment(PAPER_CONTROLLERS, (0.25,), None, _timing_runs, _timing),
    "paths": Experiment(PAPER_CONTROLLERS, (0.0, 0.25), 1, _path_runs, _paths),
    "surfaces": Experiment(FUZZY, (0.25,), 1, lambda settings: [], _surfaces),
}
"""Experiments by subcommand name; ``all`` runs every one on its defaults."""


def versions() -> dict[str, str]:
    """Python, platform and package versions of this run."""
    packages = ("psp3", "numpy", "scipy", "numba", "gymnasium", "joblib", "matplotlib", "tqdm")
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": str(os.cpu_count()),
            **{p: importlib.metadata.version(p) for p in packages}}


def run(command: str, experiments: dict[str, Settings], out: Path, jobs: int | None = -1) -> dict:
    """Run ``experiments`` (name -> settings) into ``out`` and write ``results.json``,
    ``results.csv``, ``report.md`` and the figures there; returns the results."""
    out = Path(out)
    experiments = {name: dataclasses.replace(settings, seeds=settings.seeds[:EXPERIMENTS[name].max_seeds])
                   for name, settings in experiments.items()}
    plans = {name: EXPERIMENTS[name].plan(settings) for name, settings in experiments.items()}
    merged: dict[str, Job] = {}
    for job in (job for plan in plans.values() for job in plan):
        merged[job.spec.key] = Job(job.spec, job.trace or merged.get(job.spec.key, job).trace)
    records = execute_jobs([j for j in merged.values() if not j.spec.timing], out, jobs, desc=command)
    records.update(execute_jobs([j for j in merged.values() if j.spec.timing], out, 1, desc="timing"))
    results = {
        "schema": SCHEMA, "command": command, "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "out": str(out), "jobs": jobs, "versions": versions(),
        "experiments": {name: {"settings": dataclasses.asdict(settings), **EXPERIMENTS[name].summarize(
            settings, [records[job.spec.key] for job in plans[name]], out)} for name, settings in experiments.items()},
        "runs": list(records.values()),
    }
    storage.write_json(out / "results.json", results)
    storage.write_csv(out / "results.csv", results["runs"])
    storage.write_text(out / "report.md", report.render(results))
    return results
