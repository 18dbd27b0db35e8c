"""The controller zoo: registry, PD/CTC laws, fuzzy CTC identities, files and tracking."""

import dataclasses

import numpy as np
import pytest

import controllers
from controllers.fuzzy_ctc import FuzzyCTC, fuzzy_inputs, record_training_data
from controllers.rule_learning import UnreachedRulesWarning
from psp3_gym.env import PSP3Env
from psp3_gym.references import ellipse


def run_episode(controller, noise_level=0.0, seed=0, reference="ellipse"):
    """Tip errors (m) of one episode, and whether it terminated."""
    env = PSP3Env(noise_level=noise_level, reference=reference)
    obs, info = env.reset(seed=seed)
    controller.reset()
    errors, done = [], False
    while not done:
        action, _ = controller.predict(obs, model=info["model"])
        obs, _, terminated, truncated, info = env.step(action)
        errors.append(info["tip_error"])
        done = terminated or truncated
    return np.array(errors), terminated


@pytest.fixture(scope="module")
def training_data():
    """The default ellipse run by the noise-free CTC, matrices with 25 % training noise."""
    return record_training_data("ellipse", training_noise=0.25, seed=0)


@pytest.fixture(scope="module")
def fitted(training_data):
    X, Y = training_data
    out = {}
    for name in ("t1-fctc", "it2-fctc"):
        ctrl = controllers.make(name)
        with pytest.warns(UnreachedRulesWarning):
            ctrl.fit_data(X, Y, training_noise=0.25)
        out[name] = ctrl
    return out


@pytest.fixture(scope="module")
def observations():
    env = PSP3Env(noise_level=0.25)
    obs, info = env.reset(seed=1)
    rows, models = [], []
    rng = np.random.default_rng(0)
    for _ in range(60):
        rows.append(obs)
        models.append(info["model"])
        obs, *_, info = env.step(rng.uniform(60, 110, size=3))
    return np.array(rows), models


def test_registry_builds_every_name_and_rejects_unknown():
    assert set(controllers.available()) >= {"pd", "ctc", "t1-fctc", "it2-fctc", "rl:PATH"}
    for name in ("pd", "ctc", "t1-fctc", "it2-fctc"):
        assert controllers.make(name).name == name
    assert controllers.make("pd", kp=5.0).kp == 5.0
    assert controllers.make("t1-fctc").type2 is False and controllers.make("it2-fctc").type2 is True
    with pytest.raises(ValueError, match=r"unknown controller 'it2-fcts' \(did you mean 'it2-fctc'"):
        controllers.make("it2-fcts")
    with pytest.raises(ValueError, match=r"unknown controller 'lqr'; registered: pd, ctc, t1-fctc, it2-fctc"):
        controllers.make("lqr")
    with pytest.raises(ValueError, match="rl:PATH takes no parameters"):
        controllers.make("rl:some/folder", kp=1.0)


class _Gain(controllers.Controller):
    """A test controller: tau = gain * (q_ref - q)."""

    name = "gain"

    def __init__(self, gain=1.0):
        self.gain = gain

    def _act(self, observation, model):
        obs = np.asarray(observation)
        return self.gain * (obs[..., 6:9] - obs[..., 0:3])

    def config(self):
        return {"name": self.name, "gain": self.gain}


def test_users_register_their_own_controllers_by_entry_point():
    try:
        controllers.register("test-gain", entry_point="tests.test_controllers:_Gain", gain=2.0)
        assert "test-gain" in controllers.available()
        obs = np.zeros(15)
        obs[6:9] = 1.0
        np.testing.assert_array_equal(controllers.make("test-gain").predict(obs)[0], [2.0, 2.0, 2.0])
        assert controllers.make("test-gain", gain=5.0).gain == 5.0  # defaults are overridable
        controllers.register("test-callable", entry_point=lambda: _Gain(3.0))
        assert controllers.make("test-callable").gain == 3.0
        controllers.register("test-bad", entry_point="builtins:dict")
        with pytest.raises(TypeError, match="returned a dict, not a controllers.Controller"):
            controllers.make("test-bad")
        with pytest.raises(ValueError, match="must be 'package.module:Attribute'"):
            controllers.register("test-worse", entry_point="no_colon")
            controllers.make("test-worse")
    finally:
        for name in ("test-gain", "test-callable", "test-bad", "test-worse"):
            controllers.registry._SPECS.pop(name, None)


def test_controllers_declare_what_they_need():
    pd, ctc, t1 = controllers.make("pd"), controllers.make("ctc"), controllers.make("t1-fctc")
    assert (pd.uses_model, pd.requires_fit, pd.methods) == (False, False, ())
    assert (ctc.uses_model, ctc.requires_fit) == (True, False)
    assert (t1.uses_model, t1.requires_fit, t1.methods) == (False, True, ("max", "mean"))
    assert pd.fit() is None
    with pytest.raises(NotImplementedError, match="nothing to save"):
        pd.save("x.npz")


def test_importing_the_registry_pulls_in_no_controller_module():
    import subprocess
    import sys

    code = ("import sys, controllers.registry; "
            "print(sorted(m for m in sys.modules if m.startswith('controllers.') and m not in "
            "('controllers.registry', 'controllers.base', 'controllers.classic')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"  # fuzzy and rl modules load only when made


def test_pd_and_ctc_laws_by_hand():
    obs = np.arange(15, dtype=float) / 10  # q=0..0.2, dq=.3..., q_ref=.6..., dq_ref=.9..., ddq_ref=1.2...
    pd_action, state = controllers.make("pd").predict(obs)
    assert state is None
    np.testing.assert_allclose(pd_action, 1000 * 0.6 + 100 * 0.6)
    model = {"M": 2 * np.eye(3), "C": np.ones((3, 3)), "G": np.array([1.0, 2.0, 3.0])}
    ctc_action, _ = controllers.make("ctc").predict(obs, model=model)
    servo = obs[12:15] + 10 * 0.6 + 100 * 0.6
    np.testing.assert_allclose(ctc_action, 2 * servo + obs[3:6].sum() + model["G"])
    with pytest.raises(ValueError, match="needs model=info\\['model'\\]"):
        controllers.make("ctc").predict(obs)
    with pytest.raises(ValueError, match="kp must be a finite gain >= 0"):
        controllers.make("pd", kp=-1)


def test_batched_predict_equals_per_sample(fitted, observations):
    obs, models = observations
    batch_model = {k: np.array([m[k] for m in models]) for k in ("M", "C", "G")}
    for ctrl in [controllers.make("pd"), controllers.make("ctc"), *fitted.values()]:
        batched, _ = ctrl.predict(obs, model=batch_model)
        for k in range(0, len(obs), 7):
            single, _ = ctrl.predict(obs[k], model=models[k])
            np.testing.assert_allclose(batched[k], single, rtol=1e-13, atol=1e-10)


def test_it2_with_zero_blur_and_spread_is_t1(training_data, fitted, observations):
    X, Y = training_data
    degenerate = FuzzyCTC(type2=True, blur_fraction=0.0, spread_factor=0.0)
    with pytest.warns(UnreachedRulesWarning):
        degenerate.fit_data(X, Y, training_noise=0.25)
    obs, _ = observations
    np.testing.assert_allclose(degenerate.predict(obs)[0], fitted["t1-fctc"].predict(obs)[0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(*degenerate.torque_interval, rtol=0, atol=1e-9)


def test_torque_interval_by_interval_arithmetic(fitted, observations):
    """The torque interval equals the endpoint-wise interval products (Eq. 16) and its
    midpoint equals the torque built from the approximators' midpoints."""
    ctrl = fitted["it2-fctc"]
    obs, _ = observations
    for o in obs[::10]:
        torque, _ = ctrl.predict(o)
        low, high = ctrl.model_intervals(o)
        servo = o[12:15] + 10 * (o[9:12] - o[3:6]) + 100 * (o[6:9] - o[0:3])
        factors = np.concatenate([np.tile(servo, 3), np.tile(o[3:6], 3), np.ones(3)])
        rows = np.concatenate([np.repeat(np.arange(3), 3), np.repeat(np.arange(3), 3), np.arange(3)])
        products = np.stack([low * factors, high * factors])
        lo = np.bincount(rows, products.min(axis=0), minlength=3)
        hi = np.bincount(rows, products.max(axis=0), minlength=3)
        np.testing.assert_allclose(ctrl.torque_interval[0], lo, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ctrl.torque_interval[1], hi, rtol=1e-12, atol=1e-9)
        mid = 0.5 * (low + high)
        from_midpoints = mid[0:9].reshape(3, 3) @ servo + mid[9:18].reshape(3, 3) @ o[3:6] + mid[18:21]
        np.testing.assert_allclose(torque, from_midpoints, rtol=1e-12, atol=1e-9)
        assert np.all(ctrl.torque_width > 0)


def test_corollary_1_is_sound(fitted, observations):
    """Matrices drawn inside the approximators' intervals give torques inside the torque interval."""
    ctrl = fitted["it2-fctc"]
    rng = np.random.default_rng(5)
    obs, _ = observations
    for o in obs[::6]:
        ctrl.predict(o)
        low, high = ctrl.model_intervals(o)
        tau_low, tau_high = ctrl.torque_interval
        servo = o[12:15] + 10 * (o[9:12] - o[3:6]) + 100 * (o[6:9] - o[0:3])
        for _ in range(200):
            y = rng.uniform(low, high)
            tau = y[0:9].reshape(3, 3) @ servo + y[9:18].reshape(3, 3) @ o[3:6] + y[18:21]
            assert np.all(tau >= tau_low - 1e-9) and np.all(tau <= tau_high + 1e-9)


def test_uncertainty_threshold_flags_wide_intervals(training_data, observations):
    X, Y = training_data
    obs, _ = observations
    wide = FuzzyCTC(type2=True, uncertainty_threshold=1e-3)
    narrow = FuzzyCTC(type2=True, uncertainty_threshold=1e6)
    for ctrl in (wide, narrow):
        with pytest.warns(UnreachedRulesWarning):
            ctrl.fit_data(X, Y, training_noise=0.25)
        ctrl.predict(obs[0])
    assert wide.uncertainty_exceeded and not narrow.uncertainty_exceeded


def test_save_load_round_trip(fitted, observations, tmp_path):
    obs, _ = observations
    for name, ctrl in fitted.items():
        path = ctrl.save(tmp_path / f"{name}.npz")
        loaded = FuzzyCTC.load(path)
        assert loaded.name == name and loaded.config() == ctrl.config()
        np.testing.assert_array_equal(loaded.predict(obs)[0], ctrl.predict(obs)[0])
    (tmp_path / "bad.npz").write_bytes(b"not a controller")
    with pytest.raises(ValueError, match="is not a fuzzy CTC file"):
        FuzzyCTC.load(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError):
        FuzzyCTC.load(tmp_path / "missing.npz")
    with pytest.raises(RuntimeError, match="not fitted"):
        FuzzyCTC().predict(obs[0])


def test_training_data_follows_the_design():
    short = dataclasses.replace(ellipse(), duration=0.1)
    X0, Y0 = record_training_data(short, training_noise=0.0, seed=0)
    X1, Y1 = record_training_data(short, training_noise=0.3, seed=0)
    np.testing.assert_array_equal(X0, X1)  # the loop is noise-free; only the recorded matrices are noisy
    ratio = Y1[np.abs(Y0) > 1e-9] / Y0[np.abs(Y0) > 1e-9]
    assert ratio.min() >= 0.7 and ratio.max() <= 1.3 and ratio.std() > 0.1
    assert X0.shape == (100, 4) and Y0.shape == (100, 21)  # one sample per control step
    obs = np.arange(15.0)
    np.testing.assert_array_equal(fuzzy_inputs(obs), [-1, -2, -1, -2])


def test_controllers_never_read_the_exact_plant(fitted, observations, monkeypatch):
    from psp3_gym import _kernels, robot

    def forbidden(*args, **kwargs):
        raise AssertionError("a controller evaluated the exact plant model")

    obs, models = observations
    for name in ("dynamics", "mass_matrix", "coriolis_matrix", "gravity", "bias_force"):
        monkeypatch.setattr(robot.PSP3Robot, name, forbidden)
    monkeypatch.setattr(_kernels, "batch_model", forbidden)
    for ctrl in [controllers.make("pd"), controllers.make("ctc"), *fitted.values()]:
        action, _ = ctrl.predict(obs[0], model=models[0])
        assert np.isfinite(action).all()


@pytest.mark.parametrize("method", ["max", "mean"])
def test_every_controller_follows_the_ellipse_at_zero_noise(method):
    errors = {}
    for name in ("pd", "ctc", "t1-fctc", "it2-fctc"):
        ctrl = controllers.make(name, **({"method": method} if "fctc" in name else {}))
        if "fctc" in name:
            with pytest.warns(UnreachedRulesWarning):
                ctrl.fit(training_noise=0.0, seed=0)
        e, terminated = run_episode(ctrl)
        assert not terminated and len(e) == 4000
        errors[name] = e
    assert errors["ctc"].max() < 0.05e-3
    for name in ("t1-fctc", "it2-fctc"):
        assert errors[name].max() < 1e-3  # the fuzzy model error costs well under a millimetre here
        assert errors[name].sum() > 10 * errors["ctc"].sum()
    # PD: the gravity offset, Kp dq = G, dominates (about 87 mm)
    gravity_offset = PSP3Env().robot.gravity(np.full(3, 0.3)).mean() / 1000.0
    assert errors["pd"].mean() == pytest.approx(gravity_offset, rel=0.15)
