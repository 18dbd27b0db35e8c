"""Interval type-2 (IT2) fuzzy-logic engine (docs/design.md, section 3).

* Gaussian sets: type-1 ``gaussian`` and the IT2 Gaussian with uncertain mean
  ``it2_gaussian`` (mean in ``[mean - delta, mean + delta]``).
* ``GaussianGrid``: ``p`` inputs, ``K`` sets per input, the full grid of ``R = K**p``
  rules in C order, product t-norm.
* ``karnik_mendel``: exact centre-of-sets type reduction.
* ``IntervalFuzzySystem``: one grid shared by ``n_out`` outputs with interval
  consequents ``[c - s, c + s]``. The type-1 system is the same class with
  ``delta = 0`` and ``s = 0``.

Exact type reduction. For ``y_l`` the minimising firing vector in the box
``[f_lower, f_upper]`` is a switch-point vertex: with the consequents sorted ascending,
the first ``k`` rules fire at their upper, the rest at their lower firing. Starting from
all-lower firings and raising the rules to their upper firing one at a time in
ascending order visits the ``R + 1`` switch points; raising rule ``k`` moves the ratio
towards ``y_k``, down while ``y_k`` is below it. Once some ``y_k`` is not below it, no
later one is (they are larger and the ratio only grows from there), so the first such
switch point is the exact minimum and the walk stops there.
``y_r(f, y_upper) = -y_l(f, -y_upper)``, so one kernel serves both ends. Every
denominator is a sum of non-negative terms, so it is 0 exactly when all its terms are;
such switch points are skipped. The two ends are walked in different orders, so a
degenerate interval can come out inverted by an ulp; then both ends are set to its
midpoint, which guarantees ``y_l <= y_r`` and leaves the midpoint unchanged.

Zero firing. If every upper firing of a sample is 0 (``karnik_mendel`` called with such
firings) the ratio is undefined; the fallback treats all rules as firing equally:
``y_l = mean(y_lower)``, ``y_r = mean(y_upper)`` over the rules. ``IntervalFuzzySystem``
never needs it: it computes log firings and divides all firings of a sample by the
largest upper firing (the type-reduced interval is invariant to a common scale), so the
largest upper firing is exactly 1 and Gaussian underflow far outside the training
domain cannot zero the denominator; there the output tends to the consequent of the
rule with the largest membership. Non-finite inputs give NaN outputs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "GaussianGrid",
    "IntervalFuzzySystem",
    "PackedSystems",
    "gaussian",
    "it2_gaussian",
    "karnik_mendel",
    "pack_systems",
]


def gaussian(x: np.ndarray | float, mean: np.ndarray | float, sigma: np.ndarray | float) -> np.ndarray:
    """Type-1 Gaussian membership ``exp(-(x - mean)**2 / (2 sigma**2))``, broadcasting; sigma > 0."""
    sigma = np.asarray(sigma, dtype=float)
    if np.any(sigma <= 0.0):
        raise ValueError("sigma must be > 0")
    z = (np.asarray(x, dtype=float) - mean) / sigma
    return np.exp(-0.5 * z * z)


def it2_gaussian(
    x: np.ndarray | float,
    mean: np.ndarray | float,
    sigma: np.ndarray | float,
    delta: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """IT2 Gaussian with uncertain mean in ``[mean - delta, mean + delta]``, broadcasting.

    Returns ``(lower, upper)``: upper is 1 between the two means, else the Gaussian of
    the nearer mean; lower is the Gaussian of the farther mean (the smaller of the two).
    ``delta = 0`` gives ``lower == upper == gaussian(x, mean, sigma)``. delta >= 0.
    """
    delta = np.asarray(delta, dtype=float)
    if np.any(delta < 0.0):
        raise ValueError("delta must be >= 0")
    g_left = gaussian(x, mean - delta, sigma)
    g_right = gaussian(x, mean + delta, sigma)
    x = np.asarray(x, dtype=float)
    upper = np.where(x < mean - delta, g_left, np.where(x > mean + delta, g_right, 1.0))
    return np.minimum(g_left, g_right), upper


# ----------------------------------------------------------------------------------
# Compiled kernels. Per system: ``ante`` (3, p, K) stacks the means, 1 / sigmas and
# deltas; ``rule_sets`` (R, p) holds the set index of each input in each rule;
# ``orders``, ``ys`` (2, n_out, R) the switch order and sorted consequents of each output
# for y_l (y_lower ascending) and y_r (-y_upper ascending); ``cons`` (2, R, n_out) the
# lower and upper consequents; ``crisp`` whether every delta is 0 (f_lower == f_upper).


@njit(cache=True)
def _log_firing(x, ante, rule_sets, lf_lo, lf_up):
    """Log lower/upper firing of every rule for one sample x (p,), into lf_lo, lf_up (R,)."""
    n_rules, p = rule_sets.shape
    for r in range(n_rules):
        acc_lo = 0.0
        acc_up = 0.0
        for i in range(p):
            k = rule_sets[r, i]
            dist = abs(x[i] - ante[0, i, k])
            z_lo = (dist + ante[2, i, k]) * ante[1, i, k]
            z_up = max(dist - ante[2, i, k], 0.0) * ante[1, i, k]
            acc_lo -= 0.5 * z_lo * z_lo
            acc_up -= 0.5 * z_up * z_up
        lf_lo[r] = acc_lo
        lf_up[r] = acc_up


@njit(cache=True)
def _scaled_firing(x, ante, rule_sets, f_lo, f_up):
    """Firings of one sample divided by its largest upper firing (which becomes 1)."""
    _log_firing(x, ante, rule_sets, f_lo, f_up)
    shift = f_up[0]
    for r in range(1, f_up.shape[0]):
        if f_up[r] > shift:
            shift = f_up[r]
    for r in range(f_up.shape[0]):
        f_lo[r] = np.exp(f_lo[r] - shift)
        f_up[r] = np.exp(f_up[r] - shift)


@njit(cache=True)
def _km_walk(num, den, df, ys, orders, end, j):
    """min over the switch points of sum(f y) / sum(f) for output j, from the all-lower sums
    ``num = sum(f_lo y)``, ``den = sum(f_lo)``; df = f_up - f_lo; ``ys[end, j]`` holds y
    ascending, in the order ``orders[end, j]`` (indexed in place: no array views). NaN if
    no switch point has a positive denominator."""
    for k in range(orders.shape[2]):
        y = ys[end, j, k]
        if den > 0.0 and y * den >= num:  # y_k >= ratio: no later switch point is lower
            return num / den
        i = orders[end, j, k]
        num += df[i] * y
        den += df[i]
    if den > 0.0:
        return num / den
    return np.nan  # (kept apart from the walk: a fallback in here makes it twice as slow)


@njit(cache=True)
def _uninvert(y_l, y_r):
    """In place: a rounding inversion y_l[j] > y_r[j] collapses to its midpoint."""
    for j in range(y_l.shape[0]):
        if y_l[j] > y_r[j]:
            y_l[j] = y_r[j] = 0.5 * (y_l[j] + y_r[j])


@njit(cache=True)
def _km_rows(f_lo, df, y_lo, y_up, order_l, yl_sorted, order_r, nyr_sorted):
    """Type reduction of M independent rows (M, R), df = f_up - f_lo -> y_l, y_r (M,); the
    switch orders and sorted consequents have shape (M, 1, R)."""
    n_rows, n_rules = f_lo.shape
    y_l = np.empty(n_rows)
    y_r = np.empty(n_rows)
    for m in range(n_rows):
        num_l = num_r = den = top = 0.0
        for i in range(n_rules):
            num_l += f_lo[m, i] * y_lo[m, i]
            num_r += f_lo[m, i] * y_up[m, i]
            den += f_lo[m, i]
            top = max(top, f_lo[m, i] + df[m, i])
        if top == 0.0:  # every upper firing is 0: all rules count equally
            y_l[m], y_r[m] = np.mean(y_lo[m]), np.mean(y_up[m])
        else:
            y_l[m] = _km_walk(num_l, den, df[m], yl_sorted, order_l, m, 0)
            y_r[m] = -_km_walk(-num_r, den, df[m], nyr_sorted, order_r, m, 0)
    _uninvert(y_l, y_r)
    return y_l, y_r


@njit(cache=True)
def _firing_batch(X, ante, rule_sets):
    """Raw (unscaled) lower/upper firings (N, R) of the samples X (N, p)."""
    n_samples = X.shape[0]
    n_rules = rule_sets.shape[0]
    f_lo = np.empty((n_samples, n_rules))
    f_up = np.empty((n_samples, n_rules))
    for n in range(n_samples):
        _log_firing(X[n], ante, rule_sets, f_lo[n], f_up[n])
    return np.exp(f_lo), np.exp(f_up)


@njit(cache=True)
def type_reduce(x, ante, rule_sets, orders, ys, cons, crisp, f_lo, f_up, y_lo, y_up):
    """Type-reduced interval of every output of one system at one sample x (p,), into
    y_lo, y_up (n_out,); f_lo, f_up (R,) are scratch. Layouts above."""
    _scaled_firing(x, ante, rule_sets, f_lo, f_up)
    n_rules, n_out = cons.shape[1], cons.shape[2]
    den = 0.0  # the all-lower switch point of every output: sum(f_lo y) / sum(f_lo)
    for j in range(n_out):
        y_lo[j] = 0.0
        y_up[j] = 0.0
    for r in range(n_rules):
        den += f_lo[r]
        for j in range(n_out):
            y_lo[j] += f_lo[r] * cons[0, r, j]
            y_up[j] += f_lo[r] * cons[1, r, j]
    if crisp:  # f_lower == f_upper: every switch point has that value, a weighted average
        for j in range(n_out):
            y_lo[j] /= den
            y_up[j] /= den
        return
    for r in range(n_rules):
        f_up[r] -= f_lo[r]  # f_up - f_lo
    for j in range(n_out):
        y_lo[j] = _km_walk(y_lo[j], den, f_up, ys, orders, 0, j)
        y_up[j] = -_km_walk(-y_up[j], den, f_up, ys, orders, 1, j)
    _uninvert(y_lo, y_up)


@njit(cache=True)
def _evaluate(X, ante, rule_sets, orders, ys, cons, crisp):
    """Type-reduced intervals of the samples X (N, p) -> y_lower, y_upper (N, n_out)."""
    n_samples = X.shape[0]
    n_rules, n_out = cons.shape[1], cons.shape[2]
    y_lo = np.empty((n_samples, n_out))
    y_up = np.empty((n_samples, n_out))
    f_lo = np.empty(n_rules)
    f_up = np.empty(n_rules)
    for n in range(n_samples):
        type_reduce(X[n], ante, rule_sets, orders, ys, cons, crisp, f_lo, f_up, y_lo[n], y_up[n])
    return y_lo, y_up


# ----------------------------------------------------------------------------------


def _switch_order(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ascending order along the last axis and the sorted values, both C-contiguous."""
    order = np.ascontiguousarray(np.argsort(y, axis=-1, kind="stable"))
    return order, np.ascontiguousarray(np.take_along_axis(y, order, axis=-1))


def karnik_mendel(
    f_lower: np.ndarray,
    f_upper: np.ndarray,
    y_lower: np.ndarray,
    y_upper: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact centre-of-sets type reduction, vectorised over leading dims (last axis = rules).

    ``y_l = min sum(f y_lower) / sum(f)`` and ``y_r = max sum(f y_upper) / sum(f)`` over
    firing vectors ``f`` in the box ``[f_lower, f_upper]``, taken exactly over all ``R + 1``
    switch points (module docstring). Inputs broadcast to a common shape ``(..., R)``
    with ``0 <= f_lower <= f_upper`` and ``y_lower <= y_upper``; returns ``y_l, y_r`` of
    shape ``(...)``. A sample whose upper firings are all 0 gets the fallback
    ``(mean(y_lower), mean(y_upper))`` over the rules.
    """
    fl, fu, yl, yu = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (f_lower, f_upper, y_lower, y_upper)))
    if fl.ndim == 0 or fl.shape[-1] == 0:
        raise ValueError(f"the last axis must index at least one rule, got shape {fl.shape}")
    if not all(np.all(np.isfinite(a)) for a in (fl, fu, yl, yu)):
        raise ValueError("f_lower, f_upper, y_lower and y_upper must be finite")
    if np.any(fl < 0.0):
        raise ValueError("f_lower must be >= 0")
    if np.any(fu < fl):
        raise ValueError("f_upper must be >= f_lower")
    if np.any(yu < yl):
        raise ValueError("y_upper must be >= y_lower")
    lead, n_rules = fl.shape[:-1], fl.shape[-1]
    fl, fu, yl, yu = (a.reshape(-1, n_rules) for a in (fl, fu, yl, yu))
    # Divide each row by its largest upper firing (the result is scale-invariant) so that
    # tiny or subnormal firings keep their relative precision.
    top = fu.max(axis=1, keepdims=True)
    scale = np.where(top > 0.0, top, 1.0)
    fl, fu = fl / scale, fu / scale
    order_l, yl_sorted = _switch_order(yl)
    order_r, nyr_sorted = _switch_order(-yu)
    y_l, y_r = _km_rows(np.ascontiguousarray(fl), fu - fl, np.ascontiguousarray(yl), np.ascontiguousarray(yu),
                        order_l[:, None], yl_sorted[:, None], order_r[:, None], nyr_sorted[:, None])
    return y_l.reshape(lead)[()], y_r.reshape(lead)[()]


def _as_param(name: str, a: np.ndarray, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Finite float64 read-only copy of a, optionally checked against shape."""
    a = np.array(a, dtype=float)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    a.setflags(write=False)
    return a


class GaussianGrid:
    """Antecedents: IT2 Gaussians on ``p`` inputs, ``K`` sets each, full grid of ``K**p`` rules.

    ``means, sigmas, deltas`` have shape ``(p, K)`` (input units); ``sigmas > 0``,
    ``deltas >= 0`` (``deltas = 0``: type-1 sets). Rule ``l`` takes set
    ``rule_sets[l, i]`` of input ``i``; ``l = np.ravel_multi_index(rule_sets[l], (K,) * p)``
    (C order). Firing = product t-norm of the lower (upper) memberships.
    """

    def __init__(self, means: np.ndarray, sigmas: np.ndarray, deltas: np.ndarray | None = None) -> None:
        means = _as_param("means", means)
        if means.ndim != 2 or 0 in means.shape:
            raise ValueError(f"means must have shape (p, K) with p, K >= 1, got {means.shape}")
        self._means = means
        self._sigmas = _as_param("sigmas", sigmas, means.shape)
        self._deltas = _as_param("deltas", np.zeros(means.shape) if deltas is None else deltas, means.shape)
        if np.any(self._sigmas <= 0.0):
            raise ValueError("sigmas must be > 0")
        if np.any(self._deltas < 0.0):
            raise ValueError("deltas must be >= 0")
        p, n_sets = means.shape
        grid_shape = (n_sets,) * p
        self._rule_sets = np.stack(np.unravel_index(np.arange(n_sets**p), grid_shape), axis=1).astype(np.int64)
        self._rule_sets.setflags(write=False)
        self._ante = np.stack([self._means, 1.0 / self._sigmas, self._deltas])
        self._is_type1 = not np.any(self._deltas)

    @property
    def means(self) -> np.ndarray:
        """(p, K) set centres."""
        return self._means

    @property
    def sigmas(self) -> np.ndarray:
        """(p, K) standard deviations."""
        return self._sigmas

    @property
    def deltas(self) -> np.ndarray:
        """(p, K) half-widths of the uncertain means."""
        return self._deltas

    @property
    def rule_sets(self) -> np.ndarray:
        """(R, p) set index of each input in each rule."""
        return self._rule_sets

    @property
    def n_inputs(self) -> int:
        return self._means.shape[0]

    @property
    def n_sets(self) -> int:
        return self._means.shape[1]

    @property
    def n_rules(self) -> int:
        return self._rule_sets.shape[0]

    @property
    def is_type1(self) -> bool:
        """True when every delta is 0 (crisp firing: f_lower == f_upper)."""
        return self._is_type1

    def rule_centres(self) -> np.ndarray:
        """(R, p) antecedent centre point of each rule."""
        return self._means[np.arange(self.n_inputs), self._rule_sets]

    def _samples(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """x (p,) or (N, p) as a C-contiguous (N, p) float array, and whether it was 1-D."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1 and x.shape[0] == self.n_inputs:
            return x.reshape(1, -1), True
        if x.ndim == 2 and x.shape[1] == self.n_inputs:
            return np.ascontiguousarray(x), False
        raise ValueError(f"x must have shape ({self.n_inputs},) or (N, {self.n_inputs}), got {x.shape}")

    def firing(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper firing of every rule: x (p,) or (N, p) -> (R,) or (N, R) each.

        Raw products of memberships: they underflow to 0 far outside the sets, which
        ``IntervalFuzzySystem.evaluate`` avoids by working with scaled firings.
        """
        X, single = self._samples(x)
        f_lo, f_up = _firing_batch(X, self._ante, self._rule_sets)
        return (f_lo[0], f_up[0]) if single else (f_lo, f_up)


class IntervalFuzzySystem:
    """Multi-output IT2 fuzzy system: one ``GaussianGrid`` + interval consequents.

    ``centres, spreads`` have shape ``(R, n_out)``; the consequent of rule ``l`` for
    output ``j`` is ``[centres[l, j] - spreads[l, j], centres[l, j] + spreads[l, j]]``,
    ``spreads >= 0`` (default 0). Type reduction is exact Karnik-Mendel; the per-output
    sort orders of the consequent endpoints are computed once here.
    """

    def __init__(self, grid: GaussianGrid, centres: np.ndarray, spreads: np.ndarray | None = None) -> None:
        centres = _as_param("centres", centres)
        if centres.ndim != 2 or centres.shape[0] != grid.n_rules or centres.shape[1] == 0:
            raise ValueError(f"centres must have shape ({grid.n_rules}, n_out) with n_out >= 1, got {centres.shape}")
        self._grid = grid
        self._centres = centres
        self._spreads = _as_param("spreads", np.zeros(centres.shape) if spreads is None else spreads, centres.shape)
        if np.any(self._spreads < 0.0):
            raise ValueError("spreads must be >= 0")
        self._is_type1 = grid.is_type1 and not np.any(self._spreads)
        cons = np.stack([centres - self._spreads, centres + self._spreads])  # (2, R, n_out)
        # (n_out, R) switch orders: ascending y_lower for y_l, ascending -y_upper for y_r.
        order_l, yl_sorted = _switch_order(cons[0].T)
        order_r, nyr_sorted = _switch_order(-cons[1].T)
        self._arrays = (grid._ante, grid._rule_sets, np.stack([order_l, order_r]), np.stack([yl_sorted, nyr_sorted]),
                        cons, grid.is_type1)

    @property
    def grid(self) -> GaussianGrid:
        return self._grid

    @property
    def centres(self) -> np.ndarray:
        """(R, n_out) consequent centres."""
        return self._centres

    @property
    def spreads(self) -> np.ndarray:
        """(R, n_out) consequent half-widths."""
        return self._spreads

    @property
    def n_outputs(self) -> int:
        return self._centres.shape[1]

    @property
    def is_type1(self) -> bool:
        """True when all deltas and all spreads are 0 (crisp outputs, y_lower == y_upper)."""
        return self._is_type1

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Type-reduced interval of every output: x (p,) or (N, p) -> (n_out,) or (N, n_out) each."""
        X, single = self._grid._samples(x)
        y_lo, y_up = _evaluate(X, *self._arrays)
        return (y_lo[0], y_up[0]) if single else (y_lo, y_up)

    def midpoint(self, x: np.ndarray) -> np.ndarray:
        """Midpoint of the type-reduced interval, (n_out,) or (N, n_out)."""
        y_lo, y_up = self.evaluate(x)
        return 0.5 * (y_lo + y_up)

    def to_dict(self) -> dict[str, np.ndarray]:
        """Plain arrays ``means, sigmas, deltas, centres, spreads`` (e.g. for ``np.savez``)."""
        g = self._grid
        return {
            "means": g.means.copy(),
            "sigmas": g.sigmas.copy(),
            "deltas": g.deltas.copy(),
            "centres": self._centres.copy(),
            "spreads": self._spreads.copy(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, np.ndarray]) -> IntervalFuzzySystem:
        """Inverse of ``to_dict``; accepts any mapping, e.g. the result of ``np.load``."""
        missing = {"means", "sigmas", "deltas", "centres", "spreads"} - set(d.keys())
        if missing:
            raise ValueError(f"from_dict: missing keys {sorted(missing)}")
        return cls(GaussianGrid(d["means"], d["sigmas"], d["deltas"]), d["centres"], d["spreads"])


class PackedSystems(NamedTuple):
    """``S`` fuzzy systems on grids of one shape, in the layout of the compiled kernels
    (the per-system layouts above with a leading axis ``S``; ``rule_sets`` is shared)."""

    ante: np.ndarray  # (S, 3, p, K)
    rule_sets: np.ndarray  # (R, p)
    orders: np.ndarray  # (S, 2, n_out, R)
    ys: np.ndarray  # (S, 2, n_out, R)
    cons: np.ndarray  # (S, 2, R, n_out)
    crisp: np.ndarray  # (S,) bool


def pack_systems(systems: Sequence[IntervalFuzzySystem]) -> PackedSystems:
    """The parameters of ``systems`` stacked for the compiled kernels; ValueError unless they
    share the number of inputs, sets per input and outputs."""
    if not systems:
        raise ValueError("systems must hold at least one IntervalFuzzySystem")
    shapes = {(s.grid.means.shape, s.n_outputs) for s in systems}
    if len(shapes) != 1:
        raise ValueError(f"systems must share (inputs, sets per input) and outputs, got {sorted(shapes)}")
    ante, rule_sets, orders, ys, cons, crisp = zip(*(s._arrays for s in systems), strict=True)
    return PackedSystems(np.stack(ante), rule_sets[0], np.stack(orders), np.stack(ys), np.stack(cons),
                         np.array(crisp, dtype=np.bool_))
