"""Aggregation over seeds: mean, standard deviation and a Student-t confidence interval."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy import stats

from evaluate.measures import MEASURES, performance

GROUP_FIELDS = ("controller", "method", "noise", "reference", "timing")
"""Run fields that define a setting; the runs of a setting differ only by their seed."""


def interval(values: Iterable[float], confidence: float = 0.95) -> dict:
    """``n``, ``mean``, ``std`` (ddof 1) and the Student-t ``confidence`` interval
    ``mean -+ t_{(1+c)/2, n-1} std / sqrt(n)`` (``ci_low``, ``ci_high``) of ``values``.

    ``std`` and the interval are None below two values, ``mean`` is None for none.
    """
    x = np.asarray(list(values), dtype=np.float64)
    n = int(x.size)
    mean = float(np.mean(x)) if n else None
    if n < 2:
        return {"n": n, "mean": mean, "std": None, "ci_low": None, "ci_high": None}
    std = 0.0 if np.ptp(x) == 0 else float(np.std(x, ddof=1))  # identical values: exactly 0
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * std / np.sqrt(n))
    return {"n": n, "mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half}


def _setting(record: dict) -> tuple:
    return tuple(record[f] for f in GROUP_FIELDS)


def aggregate(records: Sequence[dict]) -> list[dict]:
    """One entry per setting (:data:`GROUP_FIELDS`) of ``records``, in order of first
    appearance: the setting, its run count, the successful (``status == "ok"``) and
    terminated runs and the failed run keys, and the :func:`interval` of every measure
    of :data:`MEASURES` over the successful runs (None values skipped)."""
    groups: dict[tuple, list[dict]] = {}
    for record in records:
        groups.setdefault(_setting(record), []).append(record)
    out = []
    for setting, runs in groups.items():
        ok = [r for r in runs if r["status"] == "ok"]
        out.append({
            **dict(zip(GROUP_FIELDS, setting)),
            "n_runs": len(runs), "n_ok": len(ok), "n_terminated": sum(bool(r["terminated"]) for r in ok),
            "failed": [r["key"] for r in runs if r["status"] != "ok"],
            "measures": {m: interval(r[m] for r in ok if r[m] is not None) for m in MEASURES},
        })
    return out


def performance_by_seed(records: Sequence[dict], t1: str = "t1-fctc", t2: str = "it2-fctc") -> list[dict]:
    """Eq. 18 of ``t2`` vs ``t1`` per (method, noise, reference): computed for every seed
    both ran successfully, then summarised with :func:`interval` (%)."""
    sae = {(r["controller"], r["method"], r["noise"], r["reference"], r["seed"]): r["sae"]
           for r in records if r["status"] == "ok" and not r["timing"]}
    pairs: dict[tuple, list[tuple[int, float]]] = {}
    for (name, method, noise, reference, seed), value in sae.items():
        other = sae.get((t2, method, noise, reference, seed))
        if name == t1 and other is not None:
            pairs.setdefault((method, noise, reference), []).append((seed, performance(value, other)))
    out = []
    for (method, noise, reference), values in sorted(pairs.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        values.sort()
        out.append({"method": method, "noise": noise, "reference": reference,
                    "seeds": [s for s, _ in values], "values": [v for _, v in values],
                    **interval(v for _, v in values)})
    return out
