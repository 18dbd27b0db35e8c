"""Tests of the fuzzy-logic engine (controllers/fuzzy.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.fuzzy import GaussianGrid, IntervalFuzzySystem, gaussian, it2_gaussian, karnik_mendel, pack_systems


def exhaustive_type_reduction(fl, fu, yl, yu):
    """Reference: extreme centre-of-sets over all 2**R vertex firing vectors (den > 0)."""
    vertices = np.array(list(itertools.product([False, True], repeat=len(fl))))
    F = np.where(vertices, fu, fl)
    den = F.sum(axis=1)
    ok = den > 0
    return (F[ok] @ yl / den[ok]).min(), (F[ok] @ yu / den[ok]).max()


# Values with many exact ties and zeros.
_firing_values = st.one_of(st.sampled_from([0.0, 0.0, 0.25, 0.5, 1.0]), st.floats(0.0, 1.0, allow_subnormal=False))
_centre_values = st.one_of(st.sampled_from([-1.0, 0.0, 0.0, 2.0]), st.floats(-5.0, 5.0))
_spread_values = st.one_of(st.just(0.0), st.floats(0.0, 2.0))


@st.composite
def km_cases(draw):
    n_rules = draw(st.integers(1, 10))
    a = np.array(draw(st.lists(_firing_values, min_size=n_rules, max_size=n_rules)))
    b = np.array(draw(st.lists(_firing_values, min_size=n_rules, max_size=n_rules)))
    c = np.array(draw(st.lists(_centre_values, min_size=n_rules, max_size=n_rules)))
    s = np.array(draw(st.lists(_spread_values, min_size=n_rules, max_size=n_rules)))
    return np.minimum(a, b), np.maximum(a, b), c - s, c + s


# ----------------------------------------------------------------------------- sets


def test_gaussian_values_and_broadcasting():
    x = np.array([[0.0], [1.0], [-2.0]])
    g = gaussian(x, np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    assert g.shape == (3, 2)
    np.testing.assert_allclose(g[:, 0], [1.0, np.exp(-0.5), np.exp(-2.0)])
    np.testing.assert_allclose(g[:, 1], [np.exp(-0.125), 1.0, np.exp(-9 / 8)])
    with pytest.raises(ValueError, match="sigma"):
        gaussian(0.0, 0.0, 0.0)


def test_it2_gaussian_bounds_every_mean_in_the_interval():
    rng = np.random.default_rng(1)
    x = rng.uniform(-4, 4, size=(500, 1))
    mean, sigma, delta = rng.uniform(-1, 1, (1, 1)), rng.uniform(0.2, 2, (1, 1)), rng.uniform(0, 1, (1, 1))
    lower, upper = it2_gaussian(x, mean, sigma, delta)
    shifted = gaussian(x, mean + np.linspace(-1, 1, 41) * delta, sigma)  # (500, 41)
    assert np.all(lower <= shifted.min(axis=1, keepdims=True))
    assert np.all(shifted.max(axis=1, keepdims=True) <= upper)
    # The envelope is attained: lower at an endpoint mean, upper at the nearest mean.
    np.testing.assert_allclose(lower, shifted[:, [0, -1]].min(axis=1, keepdims=True))
    nearest = np.clip(x, mean - delta, mean + delta)
    np.testing.assert_allclose(upper, gaussian(x, nearest, sigma))


def test_it2_gaussian_upper_is_one_between_the_means_and_delta_zero_is_type1():
    x = np.linspace(0.7, 1.3, 13)
    lower, upper = it2_gaussian(x, 1.0, 0.5, 0.3)
    np.testing.assert_array_equal(upper, 1.0)
    assert np.all(lower < 1.0)
    x = np.linspace(-3, 3, 101)
    lower, upper = it2_gaussian(x, 0.4, 0.7, 0.0)
    np.testing.assert_array_equal(lower, gaussian(x, 0.4, 0.7))
    np.testing.assert_array_equal(upper, gaussian(x, 0.4, 0.7))
    with pytest.raises(ValueError, match="delta"):
        it2_gaussian(x, 0.0, 1.0, -0.1)


# ----------------------------------------------------------------- type reduction


@settings(max_examples=400, deadline=None)
@given(km_cases())
def test_karnik_mendel_equals_exhaustive_vertex_search(case):
    fl, fu, yl, yu = case
    y_l, y_r = karnik_mendel(fl, fu, yl, yu)
    if not np.any(fu > 0):
        assert (y_l, y_r) == (pytest.approx(yl.mean()), pytest.approx(yu.mean()))
        return
    ref_l, ref_r = exhaustive_type_reduction(fl, fu, yl, yu)
    assert y_l == pytest.approx(ref_l, rel=1e-12, abs=1e-12)
    assert y_r == pytest.approx(ref_r, rel=1e-12, abs=1e-12)
    assert y_l <= y_r
    firing = fu > 0
    assert yl[firing].min() - 1e-12 <= y_l and y_r <= yu[firing].max() + 1e-12
    # Any firing vector in the box gives a centroid inside [y_l, y_r].
    rng = np.random.default_rng(0)
    F = fl + rng.uniform(size=(50, fl.size)) * (fu - fl)
    den = F.sum(axis=1)
    ok = den > 0
    assert np.all(F[ok] @ yl / den[ok] >= y_l - 1e-12)
    assert np.all(F[ok] @ yu / den[ok] <= y_r + 1e-12)


def test_karnik_mendel_with_crisp_firing_is_the_weighted_average():
    rng = np.random.default_rng(2)
    f = rng.uniform(size=(30, 16))
    f[:, :5] = 0.0  # some rules do not fire
    c = rng.normal(size=(30, 16))
    s = rng.uniform(0, 0.5, size=(30, 16))
    y_l, y_r = karnik_mendel(f, f, c - s, c + s)
    np.testing.assert_allclose(y_l, (f * (c - s)).sum(1) / f.sum(1), rtol=1e-12)
    np.testing.assert_allclose(y_r, (f * (c + s)).sum(1) / f.sum(1), rtol=1e-12)


def test_karnik_mendel_vectorises_over_leading_dims_and_broadcasts():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(size=(2, 3, 4, 7))
    fl, fu = np.minimum(a, b), np.maximum(a, b)
    c = rng.normal(size=7)  # broadcast consequents
    y_l, y_r = karnik_mendel(fl, fu, c - 0.1, c + 0.1)
    assert y_l.shape == y_r.shape == (3, 4)
    for i, j in np.ndindex(3, 4):
        ref = exhaustive_type_reduction(fl[i, j], fu[i, j], c - 0.1, c + 0.1)
        np.testing.assert_allclose((y_l[i, j], y_r[i, j]), ref, rtol=1e-12)
    scalar_l, _ = karnik_mendel(fl[0, 0], fu[0, 0], c, c)
    assert np.ndim(scalar_l) == 0


def test_karnik_mendel_is_scale_invariant_down_to_subnormal_firings():
    rng = np.random.default_rng(9)
    a, b = rng.uniform(size=(2, 8))
    fl, fu = np.minimum(a, b), np.maximum(a, b)
    y = rng.normal(size=8)
    ref = karnik_mendel(fl, fu, y - 0.3, y + 0.3)
    np.testing.assert_allclose(karnik_mendel(1e-300 * fl, 1e-300 * fu, y - 0.3, y + 0.3), ref, rtol=1e-12)
    # A single subnormal firing: its rule's consequent, not a rounding artefact.
    np.testing.assert_array_equal(karnik_mendel([0.0, 0.0], [5e-324, 0.0], [-1.5, -1.0], [-0.5, -1.0]), (-1.5, -0.5))


def test_karnik_mendel_zero_firing_fallback_and_validation():
    yl, yu = np.array([[1.0, 2.0, 6.0], [1.0, 2.0, 6.0]]), np.array([[1.5, 2.0, 7.0], [1.5, 2.0, 7.0]])
    fl = np.zeros((2, 3))
    fu = np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    y_l, y_r = karnik_mendel(fl, fu, yl, yu)
    np.testing.assert_allclose(y_l, [3.0, 2.0])  # all-zero row: mean of the consequents
    np.testing.assert_allclose(y_r, [3.5, 2.0])  # second row: the only firing rule
    with pytest.raises(ValueError, match="f_lower"):
        karnik_mendel(-fu, fu, yl, yu)
    with pytest.raises(ValueError, match="f_upper"):
        karnik_mendel(fu, fl, yl, yu)
    with pytest.raises(ValueError, match="y_upper"):
        karnik_mendel(fl, fu, yu, yl)
    with pytest.raises(ValueError, match="finite"):
        karnik_mendel(fl, fu * np.nan, yl, yu)
    with pytest.raises(ValueError, match="at least one rule"):
        karnik_mendel(np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0)))


# ----------------------------------------------------------------- grid and system


def make_system(p=4, n_sets=2, n_out=21, delta=0.15, spread=0.1, seed=0):
    rng = np.random.default_rng(seed)
    means = np.sort(rng.uniform(-1, 1, size=(p, n_sets)), axis=1)
    sigmas = rng.uniform(0.3, 0.8, size=(p, n_sets))
    grid = GaussianGrid(means, sigmas, np.full((p, n_sets), delta))
    centres = rng.normal(size=(n_sets**p, n_out))
    return IntervalFuzzySystem(grid, centres, spread * np.abs(centres))


def test_grid_firing_is_product_of_memberships_in_c_order():
    system = make_system(p=3, n_sets=3)
    g = system.grid
    x = np.array([0.1, -0.4, 0.7])
    lower, upper = it2_gaussian(x[:, None], g.means, g.sigmas, g.deltas)  # (p, K)
    f_lo, f_up = g.firing(x)
    assert f_lo.shape == (27,)
    for sets in itertools.product(range(3), repeat=3):
        rule = np.ravel_multi_index(sets, (3, 3, 3))
        np.testing.assert_array_equal(g.rule_sets[rule], sets)
        assert f_lo[rule] == pytest.approx(np.prod(lower[np.arange(3), sets]), rel=1e-12)
        assert f_up[rule] == pytest.approx(np.prod(upper[np.arange(3), sets]), rel=1e-12)
    X = np.stack([x, -x])
    F_lo, F_up = g.firing(X)
    assert F_lo.shape == (2, 27)
    np.testing.assert_allclose(F_up[0], f_up, rtol=1e-15)


def test_type1_system_is_the_weighted_average():
    rng = np.random.default_rng(4)
    it2 = make_system()
    g = it2.grid
    t1 = IntervalFuzzySystem(GaussianGrid(g.means, g.sigmas, 0.0 * g.deltas), it2.centres)
    assert t1.is_type1 and not it2.is_type1
    X = rng.uniform(-1.5, 1.5, size=(20, 4))
    mu = gaussian(X[:, :, None], g.means, g.sigmas)  # (N, p, K)
    f = np.prod(mu[:, np.arange(4), g.rule_sets], axis=2)  # (N, R)
    expected = f @ it2.centres / f.sum(axis=1, keepdims=True)
    y_lo, y_up = t1.evaluate(X)
    np.testing.assert_allclose(y_lo, expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(y_lo, y_up)
    np.testing.assert_array_equal(t1.midpoint(X), y_lo)


def test_crisp_firing_with_interval_consequents_matches_karnik_mendel():
    it2 = make_system(delta=0.0, spread=0.2)
    assert it2.grid.is_type1 and not it2.is_type1
    X = np.random.default_rng(5).uniform(-1, 1, size=(10, 4))
    f_lo, f_up = it2.grid.firing(X)
    ref = karnik_mendel(f_lo[:, None, :], f_up[:, None, :], (it2.centres - it2.spreads).T, (it2.centres + it2.spreads).T)
    np.testing.assert_allclose(it2.evaluate(X), ref, rtol=1e-12, atol=1e-14)


def test_it2_evaluate_matches_karnik_mendel_of_the_firing():
    it2 = make_system()
    X = np.random.default_rng(6).uniform(-1.5, 1.5, size=(25, 4))
    f_lo, f_up = it2.grid.firing(X)
    ref_l, ref_r = karnik_mendel(
        f_lo[:, None, :], f_up[:, None, :], (it2.centres - it2.spreads).T, (it2.centres + it2.spreads).T
    )
    y_lo, y_up = it2.evaluate(X)
    assert y_lo.shape == (25, 21)
    np.testing.assert_allclose(y_lo, ref_l, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(y_up, ref_r, rtol=1e-12, atol=1e-14)
    assert np.all(y_lo <= y_up)
    # The interval is wider than that of the crisp-firing system with the same spreads.
    g = it2.grid
    crisp = IntervalFuzzySystem(GaussianGrid(g.means, g.sigmas), it2.centres, it2.spreads)
    c_lo, c_up = crisp.evaluate(X)
    assert np.all(y_lo <= c_lo + 1e-12) and np.all(c_up <= y_up + 1e-12)


@pytest.mark.parametrize("delta", [0.0, 0.15])
def test_batched_evaluate_equals_per_sample(delta):
    system = make_system(delta=delta)
    X = np.random.default_rng(7).uniform(-1.5, 1.5, size=(15, 4))
    y_lo, y_up = system.evaluate(X)
    for n in range(15):
        lo, up = system.evaluate(X[n])
        assert lo.shape == (21,)
        np.testing.assert_array_equal(lo, y_lo[n])
        np.testing.assert_array_equal(up, y_up[n])
    np.testing.assert_array_equal(system.midpoint(X), 0.5 * (y_lo + y_up))


def test_far_outside_inputs_take_the_rule_of_largest_membership_not_the_fallback():
    system = make_system()
    g = system.grid
    x = g.means[:, 0] - 1e3  # far below every set
    assert not np.any(g.firing(x)[1])  # raw firings underflow to 0
    # Log upper firing, computed here independently; its argmax is the dominant rule.
    z = np.maximum(np.abs(x[:, None] - g.means) - g.deltas, 0.0) / g.sigmas
    log_f = (-0.5 * z**2)[np.arange(4), g.rule_sets].sum(axis=1)
    top = np.argmax(log_f)
    assert np.sort(log_f)[-2] < log_f[top] - 100  # it dominates by far more than e**100
    y_lo, y_up = system.evaluate(x)
    np.testing.assert_allclose(y_lo, system.centres[top] - system.spreads[top], rtol=1e-12)
    np.testing.assert_allclose(y_up, system.centres[top] + system.spreads[top], rtol=1e-12)
    y_lo, y_up = system.evaluate(np.array([0.0, np.nan, 0.0, 0.0]))
    assert np.all(np.isnan(y_lo)) and np.all(np.isnan(y_up))


def test_to_dict_from_dict_round_trip_through_npz(tmp_path):
    system = make_system()
    np.savez(tmp_path / "fuzzy.npz", **system.to_dict())
    with np.load(tmp_path / "fuzzy.npz") as data:
        loaded = IntervalFuzzySystem.from_dict(data)
    X = np.random.default_rng(8).uniform(-1, 1, size=(5, 4))
    np.testing.assert_array_equal(loaded.evaluate(X), system.evaluate(X))
    for key, value in system.to_dict().items():
        np.testing.assert_array_equal(loaded.to_dict()[key], value)
    with pytest.raises(ValueError, match="spreads"):
        IntervalFuzzySystem.from_dict({k: v for k, v in system.to_dict().items() if k != "spreads"})


def test_parameters_are_validated_and_frozen():
    system = make_system()
    g = system.grid
    with pytest.raises(ValueError, match="sigmas"):
        GaussianGrid(g.means, -g.sigmas)
    with pytest.raises(ValueError, match="deltas"):
        GaussianGrid(g.means, g.sigmas, -g.deltas)
    with pytest.raises(ValueError, match="centres must have shape"):
        IntervalFuzzySystem(g, system.centres[:5])
    with pytest.raises(ValueError, match="spreads"):
        IntervalFuzzySystem(g, system.centres, -system.spreads)
    with pytest.raises(ValueError, match=r"x must have shape \(4,\)"):
        system.evaluate(np.zeros(3))
    with pytest.raises(ValueError):  # precomputed switch orders cannot go stale
        system.centres[0, 0] = 1.0


def test_pack_systems_stacks_systems_of_one_grid_shape():
    a, b = make_system(seed=0), make_system(seed=1, delta=0.0)
    packed = pack_systems([a, b])
    assert packed.ante.shape == (2, 3, 4, 2) and packed.cons.shape == (2, 2, 16, 21)
    np.testing.assert_array_equal(packed.crisp, [False, True])
    np.testing.assert_array_equal(packed.cons[1, 1], b.centres + b.spreads)
    np.testing.assert_array_equal(packed.ante[0, 0], a.grid.means)
    np.testing.assert_array_equal(packed.ante[0, 1], 1.0 / a.grid.sigmas)
    with pytest.raises(ValueError, match=r"systems must share \(inputs, sets per input\) and outputs"):
        pack_systems([a, make_system(n_sets=3)])
    with pytest.raises(ValueError, match="at least one"):
        pack_systems([])
