"""``psp3-eval``: the paper's experiments from the command line.

    psp3-eval all --out results/paper
    psp3-eval table2 --controllers pd,ctc,t1-fctc,it2-fctc --noise 0,0.25 --seeds 5 --jobs 2 --out results/table2

Bad arguments exit with status 2 and a message saying what is accepted.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import controllers
from evaluate.experiments import EXPERIMENTS, Settings, run
from psp3_gym.references import make_reference

DESCRIPTIONS = {
    "table2": "all four controllers at alpha = 0 and 0.25 (paper Table 2)",
    "sweep": "CTC, T1 and IT2 over alpha = 0, 0.05, ..., 0.5: SAE and Eq. 18 against alpha (paper Fig. 12)",
    "timing": "compute time of one control step of each controller, runs alone (paper Table 3)",
    "paths": "3-D and top views of the followed paths, first seed (paper Figs. 9-10)",
    "surfaces": "m31 and g31 control surfaces of T1 vs IT2 at zero velocity, first seed (paper Fig. 11)",
    "all": "every experiment above on its defaults, and the report",
}
CONTROL_PERIOD = 1e-3
"""The env's control period, s: a shortened reference must last a multiple of it."""


def _items(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"expected a comma-separated list without empty items, got {text!r}")
    return items


def controller_list(text: str) -> tuple[str, ...]:
    """Registry names (or ``rl:PATH`` with a loadable model file), comma-separated."""
    names = _items(text)
    for name in names:
        try:
            if controllers.spec(name).is_prefix:
                controllers.make(name)  # load it now: a bad model file is a bad argument
        except Exception as exc:
            raise argparse.ArgumentTypeError(f"cannot use controller {name!r}: {exc}") from None
    return tuple(dict.fromkeys(names))


def noise_list(text: str) -> tuple[float, ...]:
    """Noise levels alpha in [0, 1], comma-separated."""
    levels = []
    for item in _items(text):
        try:
            level = float(item)
        except ValueError:
            level = math.nan
        if not 0.0 <= level <= 1.0:
            raise argparse.ArgumentTypeError(
                f"noise levels must be comma-separated numbers in [0, 1] (e.g. 0,0.25), got {item!r}")
        levels.append(level)
    return tuple(dict.fromkeys(levels))


def method_list(text: str) -> tuple[str, ...]:
    """Rule-learning methods of the fuzzy controllers: ``max`` and/or ``mean``."""
    methods = _items(text)
    bad = [m for m in methods if m not in ("max", "mean")]
    if bad:
        raise argparse.ArgumentTypeError(f"methods must be max and/or mean (e.g. max,mean), got {bad[0]!r}")
    return tuple(dict.fromkeys(methods))


def seed_count(text: str) -> tuple[int, ...]:
    """A number of seeds n >= 1, giving seeds 0 .. n-1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"--seeds must be an integer >= 1 (seeds 0..n-1), got {text!r}")
    return tuple(range(n))


def reference_name(text: str) -> str:
    """A reference name the env accepts."""
    try:
        make_reference(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def duration(text: str) -> float:
    """A positive reference length in s, a multiple of the 1 ms control period."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    steps = value / CONTROL_PERIOD if math.isfinite(value) else math.nan
    if not (value > 0 and abs(steps - round(steps)) < 1e-6):
        raise argparse.ArgumentTypeError(
            f"--duration must be a positive number of seconds, a multiple of the 1 ms control period "
            f"(e.g. 0.2), got {text!r}")
    return round(steps) * CONTROL_PERIOD


def job_count(text: str) -> int:
    """joblib's n_jobs: a non-zero integer (-1: every core, 1: in this process)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n == 0:
        raise argparse.ArgumentTypeError(f"--jobs must be a non-zero integer (-1: all cores), got {text!r}")
    return n


def _fmt(values: Sequence) -> str:
    return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)


def build_parser() -> argparse.ArgumentParser:
    """The ``psp3-eval`` argument parser, one subcommand per experiment and ``all``."""
    parser = argparse.ArgumentParser(prog="psp3-eval", description="The paper's experiments, seeded, with "
                                     "95% intervals, figures and a report beside the paper's numbers.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command, description in DESCRIPTIONS.items():
        p = sub.add_parser(command, help=description, description=description)
        experiment = EXPERIMENTS.get(command)
        if experiment is not None and command != "surfaces":
            p.add_argument("--controllers", type=controller_list, default=experiment.controllers,
                           metavar="NAMES",
                           help=f"comma-separated, from {', '.join(controllers.available())} "
                                f"(default {_fmt(experiment.controllers)})")
        if experiment is not None:
            p.add_argument("--noise", type=noise_list, default=experiment.noise, metavar="ALPHAS",
                           help="noise levels alpha in [0, 1] (Eq. 17), comma-separated"
                                + ("; the first is used" if command == "surfaces" else "")
                                + f" (default {_fmt(experiment.noise)})")
        p.add_argument("--methods", type=method_list, default=("max", "mean"), metavar="METHODS",
                       help="rule learning of the fuzzy controllers: max (the paper's look-up table) and/or mean "
                            "(default both)")
        p.add_argument("--seeds", type=seed_count, default=tuple(range(5)), metavar="N",
                       help="number of seeds n: seeds 0..n-1 (seed s: env seed s and training seed s; default 5)")
        p.add_argument("--reference", type=reference_name, default="ellipse", metavar="NAME",
                       help="ellipse (default), figure-eight, random or random-SEED")
        p.add_argument("--duration", type=duration, default=None, metavar="SECONDS",
                       help="shorten the reference to this many seconds (quick runs)")
        p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default results/COMMAND)")
        p.add_argument("--jobs", type=job_count, default=-1, metavar="N",
                       help="parallel runs (joblib n_jobs; default -1: every core, 1: in this process)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    common = {"methods": args.methods, "seeds": args.seeds, "reference": args.reference, "duration": args.duration}
    names = list(EXPERIMENTS) if args.command == "all" else [args.command]
    experiments = {
        name: Settings(controllers=getattr(args, "controllers", EXPERIMENTS[name].controllers),
                       noise=getattr(args, "noise", EXPERIMENTS[name].noise), **common)
        for name in names}
    out = args.out if args.out is not None else Path("results") / args.command
    run(args.command, experiments, out, args.jobs)
    print(f"results in {out}: results.json, results.csv, report.md")
    return 0
