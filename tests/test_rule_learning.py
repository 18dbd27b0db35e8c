"""Tests of the rule learning (controllers/rule_learning.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.fuzzy import gaussian
from controllers.rule_learning import (
    SIGMA_PER_SUBDOMAIN,
    UnreachedRulesWarning,
    antecedent_partition,
    consequent_spreads,
    fit_fuzzy_system,
    wang_mendel,
)

# Test function on the box [0, 1] x [-1, 1] x [0, 2] and bounds of its partial derivatives
# there: d0 = 2 cos(2 x0) + cos(x2) -> |d0| <= 3; d1 = x1 -> |d1| <= 1;
# d2 = -x0 sin(x2) -> |d2| <= 1. The second output is linear with gradient (1, -2, 0.5).
BOX = np.array([[0.0, 1.0], [-1.0, 1.0], [0.0, 2.0]])
GRAD_BOUND = np.array([[3.0, 1.0, 1.0], [1.0, 2.0, 0.5]])  # (n_out, p)


def truth(X):
    f1 = np.sin(2 * X[:, 0]) + 0.5 * X[:, 1] ** 2 + X[:, 0] * np.cos(X[:, 2]) + 3.0
    f2 = X[:, 0] - 2 * X[:, 1] + 0.5 * X[:, 2] + 4.0
    return np.stack([f1, f2], axis=1)


def grid_samples(n):
    """Dense product grid of n points per input over BOX (N = n**3, 3) and its spacing."""
    axes = [np.linspace(lo, hi, n) for lo, hi in BOX]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return X, (BOX[:, 1] - BOX[:, 0]) / (n - 1)


# ---------------------------------------------------------------------- partition


@pytest.mark.parametrize("n_sets", [1, 2, 3])
def test_partition_centres_widths_and_half_crossing(n_sets):
    X = np.random.default_rng(0).uniform(BOX[:, 0], BOX[:, 1], size=(500, 3))
    grid = antecedent_partition(X, n_sets=n_sets, blur_fraction=0.1)
    lo, hi = X.min(axis=0), X.max(axis=0)
    length = (hi - lo) / n_sets
    np.testing.assert_allclose(grid.means, lo[:, None] + (np.arange(n_sets) + 0.5) * length[:, None])
    np.testing.assert_allclose(grid.deltas, 0.1 * np.repeat(length[:, None], n_sets, axis=1))
    boundaries = lo[:, None] + np.arange(n_sets + 1) * length[:, None]  # (p, K + 1)
    for k in range(n_sets):  # each Gaussian is 0.5 on both ends of its sub-domain
        for b in (k, k + 1):
            np.testing.assert_allclose(gaussian(boundaries[:, b], grid.means[:, k], grid.sigmas[:, k]), 0.5)
    assert grid.n_rules == n_sets**3
    assert antecedent_partition(X, blur_fraction=0.0).is_type1


def test_sigma_fraction_sets_the_width_per_sub_domain():
    X = np.random.default_rng(0).uniform(BOX[:, 0], BOX[:, 1], size=(500, 3))
    length = (X.max(axis=0) - X.min(axis=0)) / 2
    assert SIGMA_PER_SUBDOMAIN == pytest.approx(0.42466, abs=1e-5)  # 1 / (2 sqrt(2 ln 2))
    np.testing.assert_array_equal(antecedent_partition(X).sigmas,
                                  antecedent_partition(X, sigma_fraction=SIGMA_PER_SUBDOMAIN).sigmas)
    narrow = antecedent_partition(X, sigma_fraction=0.2)
    np.testing.assert_allclose(narrow.sigmas, 0.2 * np.repeat(length[:, None], 2, axis=1), rtol=1e-15)
    # on the sub-domain boundary (a distance L / 2 from both centres) the membership is
    # exp(-(1 / 2) / (2 f^2)) = exp(-1 / (8 f^2)): 0.5 at the default, e^-3.125 at f = 0.2
    boundary = 0.5 * (narrow.means[:, 0] + narrow.means[:, 1])
    np.testing.assert_allclose(gaussian(boundary, narrow.means[:, 0], narrow.sigmas[:, 0]), np.exp(-3.125), rtol=1e-12)
    np.testing.assert_array_equal(narrow.means, antecedent_partition(X).means)  # the centres do not move


def test_partition_degenerate_range_names_the_input():
    X = np.random.default_rng(1).uniform(size=(50, 4))
    X[:, 2] = 0.3
    with pytest.raises(ValueError, match=r"input 2: \[0\.3, 0\.3\]") as err:
        antecedent_partition(X)
    assert "input 0" not in str(err.value)
    with pytest.warns(UserWarning, match=r"inputs \[2\]"):
        grid = antecedent_partition(X, min_width=0.02)
    np.testing.assert_allclose(grid.means[2], [0.295, 0.305])
    np.testing.assert_allclose(grid.means[0], antecedent_partition(X[:, [0, 1]]).means[0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_sets": 0}, "n_sets"),
        ({"n_sets": 1.5}, "n_sets"),
        ({"n_sets": True}, "n_sets must be an integer >= 1"),
        ({"blur_fraction": -0.1}, r"blur_fraction must be a finite number in \[0, 0.5\], got -0.1"),
        ({"blur_fraction": 0.6}, "blur_fraction"),
        ({"blur_fraction": True}, "blur_fraction must be a real number"),
        ({"sigma_fraction": 0.0}, "sigma_fraction must be a finite number > 0, got 0.0"),
        ({"sigma_fraction": np.inf}, "sigma_fraction must be a finite number > 0"),
        ({"min_width": 0.0}, "min_width must be a finite number > 1e-12"),
    ],
)
def test_partition_rejects_bad_parameters(kwargs, match):
    X = np.random.default_rng(2).uniform(size=(20, 2))
    with pytest.raises(ValueError, match=match):
        antecedent_partition(X, **kwargs)


# -------------------------------------------------------------------- Wang-Mendel


@pytest.mark.parametrize("n", [20, 23])  # 23: every centre is half-way between samples (worst case)
def test_wang_mendel_max_reproduces_the_function_at_the_rule_centres(n):
    """Noise-free dense grid, spacing h. The degree is separable in the inputs, so the
    highest-degree sample of a rule is its per-input nearest grid point, |x_i - m_i| <= h_i / 2;
    by the mean-value theorem |c - f(m)| <= sum_i sup|df/dx_i| h_i / 2."""
    X, h = grid_samples(n)
    grid = antecedent_partition(X, n_sets=2)
    centres, report = wang_mendel(X, truth(X), grid, method="max")
    assert report.unreached.size == 0 and report.counts.sum() == X.shape[0]
    error = np.abs(centres - truth(grid.rule_centres()))  # (8, 2)
    bound = 0.5 * GRAD_BOUND @ h  # (2,)
    assert np.all(error <= bound + 1e-12)


def test_wang_mendel_max_picks_the_nearest_sample():
    X, h = grid_samples(20)  # centres 4.75 spacings from the range ends: no ties
    grid = antecedent_partition(X)
    centres, _ = wang_mendel(X, truth(X), grid, method="max")
    rule_points = grid.rule_centres()
    nearest = BOX[:, 0] + np.round((rule_points - BOX[:, 0]) / h) * h
    np.testing.assert_allclose(centres, truth(nearest), rtol=1e-12)
    assert np.abs(centres - truth(rule_points)).max() > 1e-3  # not trivially exact


def test_wang_mendel_max_is_exact_when_the_centres_are_samples():
    X, _ = grid_samples(21)  # 20 intervals: the centres at 1/4 and 3/4 of each range are grid points
    grid = antecedent_partition(X)
    centres, _ = wang_mendel(X, truth(X), grid, method="max")
    np.testing.assert_allclose(centres, truth(grid.rule_centres()), rtol=1e-12)


def test_wang_mendel_mean_is_less_noisy_than_max():
    """Multiplicative noise m (1 + alpha r), r ~ U[-1, 1]: "max" keeps one sample, whose
    variance over seeds is alpha**2 / 3 * f(x*)**2; "mean" averages hundreds of samples."""
    X, _ = grid_samples(12)
    clean = truth(X)
    grid = antecedent_partition(X)
    alpha = 0.2
    fits = {"max": [], "mean": []}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        Y = clean * (1 + alpha * rng.uniform(-1, 1, size=clean.shape))
        for method in fits:
            fits[method].append(wang_mendel(X, Y, grid, method=method)[0])
    var = {method: np.var(np.array(c), axis=0, ddof=1) for method, c in fits.items()}  # (8, 2)
    chosen = wang_mendel(X, clean, grid, method="max")[0]  # f at each rule's best sample
    ratio = var["max"] / (alpha**2 / 3 * chosen**2)
    assert 0.6 < ratio.mean() < 1.4  # 16 variance estimates with 19 dof each
    assert var["mean"].mean() < 0.05 * var["max"].mean()


def test_unreached_rules_are_filled_reported_and_warned():
    t = np.linspace(0.0, 1.0, 101)
    X = np.stack([t, t], axis=1)  # the diagonal: only rules (0, 0) and (1, 1) are voted for
    Y = np.stack([t, 10 * t], axis=1)
    grid = antecedent_partition(X)
    with pytest.warns(UnreachedRulesWarning, match=r"2 of 4 rules .* \[1, 2\]"):
        centres, report = wang_mendel(X, Y, grid, method="max")
    np.testing.assert_array_equal(report.unreached, [1, 2])
    np.testing.assert_array_equal(report.counts, [51, 0, 0, 50])
    assert report.max_degree[1] == report.max_degree[2] == 0.0
    assert report.filled_from == {1: (0, 3), 2: (0, 3)}
    np.testing.assert_allclose(centres[[1, 2]], 0.5 * (centres[0] + centres[3]) * np.ones((2, 1)))
    assert "2/4 rules reached" in report.summary()


def test_wang_mendel_rejects_bad_arguments():
    X, _ = grid_samples(5)
    grid = antecedent_partition(X)
    with pytest.raises(ValueError, match="method must be one of"):
        wang_mendel(X, truth(X), grid, method="median")
    with pytest.raises(ValueError, match="same number of samples"):
        wang_mendel(X, truth(X)[:-1], grid)
    with pytest.raises(ValueError, match="3 columns"):
        wang_mendel(X[:, :2], truth(X), grid)


# ------------------------------------------------------------ spreads and fit


def test_consequent_spreads():
    c = np.array([[-2.0, 0.0], [1.0, 4.0]])
    np.testing.assert_allclose(consequent_spreads(c, 0.25, 2.0), [[1.0, 0.0], [0.5, 2.0]])
    with pytest.raises(ValueError, match="noise_level"):
        consequent_spreads(c, -0.1)
    with pytest.raises(ValueError, match="spread_factor"):
        consequent_spreads(c, 0.1, np.nan)


def test_fit_fuzzy_system_builds_it2_and_type1_systems():
    X, _ = grid_samples(9)
    Y = truth(X)
    it2, report = fit_fuzzy_system(X, Y, noise_level=0.1, method="mean")
    assert not it2.is_type1 and it2.n_outputs == 2 and report.method == "mean"
    np.testing.assert_array_equal(report.counts.sum(), X.shape[0])
    np.testing.assert_allclose(it2.spreads, 0.1 * np.abs(it2.centres))
    np.testing.assert_allclose(it2.grid.deltas[:, 0], 0.1 * (BOX[:, 1] - BOX[:, 0]) / 2)
    t1, _ = fit_fuzzy_system(X, Y, blur_fraction=0.0, noise_level=0.0, method="mean")
    assert t1.is_type1
    np.testing.assert_array_equal(t1.centres, it2.centres)
    # The type-1 firing lies in the IT2 firing box and c in [c - s, c + s], so the IT2
    # interval contains the T1 output.
    x = np.random.default_rng(3).uniform(BOX[:, 0] - 0.2, BOX[:, 1] + 0.2, size=(50, 3))
    y_lo, y_up = it2.evaluate(x)
    y_t1 = t1.midpoint(x)
    assert np.all(y_lo <= y_t1) and np.all(y_t1 <= y_up)
    assert np.all(y_up - y_lo > 0.1 * np.abs(y_t1))  # at least the consequent spread
