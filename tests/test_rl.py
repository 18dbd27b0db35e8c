"""Reinforcement learning: wrappers, hyperparameters, training, the model folder, ``rl:PATH``, the CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import controllers  # noqa: E402
from controllers.rl import INSTALL_HINT  # noqa: E402
from controllers.rl.agent import RLController  # noqa: E402
from controllers.rl.hyperparams import parse_overrides, resolve  # noqa: E402
from controllers.rl.settings import ALGORITHMS, TrainSettings, make_env  # noqa: E402
from controllers.rl.train import main, train  # noqa: E402
from controllers.rl.wrappers import (ForceAction, ForceMap, HoldAction, StepTimer, TerminationPenalty,  # noqa: E402
                                     tracking_features)
from psp3_gym.env import PSP3Env  # noqa: E402

DURATION = 0.2  # s: a 200-step reference keeps training runs to seconds
TINY = {"n_timesteps": 300, "learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [32, 32]}}


def short_env(**kw) -> PSP3Env:
    return PSP3Env(reference=TrainSettings(duration=DURATION).make_reference(), **kw)


def episode(ctrl, noise: float = 0.0, seed: int = 0):
    """Plain evaluation loop at the env's 1 ms: forces (T, 3) and tip errors (T,)."""
    env = short_env(noise_level=noise)
    obs, info = env.reset(seed=seed)
    ctrl.reset()
    taus, errors, done = [], [], False
    while not done:
        action, state = ctrl.predict(obs, model=info["model"])
        assert state is None and action.shape == (3,)
        obs, _, terminated, truncated, info = env.step(action)
        taus.append(info["tau"]), errors.append(info["tip_error"])
        done = terminated or truncated
    return np.array(taus), np.array(errors)


@pytest.fixture(scope="module")
def sac_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rl") / "sac"
    summary = train(TrainSettings(duration=DURATION, hyperparams=TINY), out, eval_freq=100, checkpoint_freq=150,
                    progress=False)
    assert summary["policy_steps"] == 300
    return out


@pytest.fixture(scope="module")
def pd_residual_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rl") / "res-pd"
    train(TrainSettings(duration=DURATION, residual="pd", action_scale=50.0, hyperparams={**TINY, "n_timesteps": 100}),
          out, eval_freq=0, progress=False)
    return out


@pytest.fixture
def observation() -> np.ndarray:
    obs, _ = short_env().reset(seed=0)
    return obs + np.array([1e-3, -2e-3, 5e-4, 0.01, 0.0, -0.02] + [0.0] * 9)


# --- wrappers --------------------------------------------------------------------------------

def test_tracking_features(observation):
    features = tracking_features(observation)
    assert features.shape == (21,)
    np.testing.assert_array_equal(features[:15], observation)
    np.testing.assert_array_equal(features[15:18], observation[6:9] - observation[0:3])
    np.testing.assert_array_equal(features[18:21], observation[9:12] - observation[3:6])
    assert tracking_features(np.stack([observation] * 4)).shape == (4, 21)


def test_force_map_arithmetic(observation):
    pd = controllers.make("pd")
    base, _ = pd.predict(observation)
    residual = ForceMap(50.0, pd)
    np.testing.assert_array_equal(residual(np.zeros(3), observation), base)  # zero learned action: the base exactly
    np.testing.assert_allclose(residual(np.array([0.5, -1.0, 2.0]), observation), base + [25.0, -50.0, 50.0])
    np.testing.assert_allclose(ForceMap(500.0)(np.array([0.2, -0.4, 3.0]), observation), [100.0, -200.0, 500.0])
    with pytest.raises(ValueError, match="scale"):
        ForceMap(0.0)


def test_force_action_gives_model_based_base_the_previous_model():
    ctc = controllers.make("ctc")
    env = ForceAction(PSP3Env(noise_level=0.25), ForceMap(100.0, ctc))
    obs, info = env.reset(seed=3)
    for _ in range(3):
        expected, _ = ctc.predict(obs, model=info["model"])
        obs, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
        np.testing.assert_array_equal(info["tau"], np.clip(expected, -500, 500))
    assert env.action_space.shape == (3,) and env.action_space.high.max() == 1.0


def test_hold_action_repeats_and_averages():
    timer = StepTimer(short_env())
    env = HoldAction(ForceAction(timer, ForceMap(100.0, controllers.make("pd"))), repeat=7)
    env.reset(seed=0)
    inner_rewards = []
    original_step = timer.step

    def recording_step(action):
        result = original_step(action)
        inner_rewards.append(result[1])
        return result

    timer.step = recording_step
    _, reward, _, truncated, _ = env.step(np.zeros(3))
    assert timer.steps == 7 and not truncated
    assert reward == pytest.approx(np.mean(inner_rewards))
    steps = 1
    while not truncated:  # 200 env steps: the last action is held for 200 - 28 * 7 = 4 steps only
        _, _, _, truncated, _ = env.step(np.zeros(3))
        steps += 1
    assert steps == 29 and timer.steps == 200 and timer.seconds > 0


def test_termination_penalty():
    env = TerminationPenalty(ForceAction(PSP3Env(), ForceMap(500.0)), rate=100.0, hold=4)
    env.reset(seed=0)
    for _ in range(4000):  # no force at all: the star falls out of the workspace
        _, reward, terminated, truncated, info = env.step(np.zeros(3))
        if terminated or truncated:
            break
    assert terminated
    left = 4000 - env.unwrapped.sim.step_index[0]  # env steps left in the reference
    assert 0 < left < 4000
    assert reward == pytest.approx(info["reward_tip"] + info["reward_force"] - 100.0 * np.ceil(left / 4))


def test_make_env_stack():
    env, timer = make_env(TrainSettings(duration=DURATION, control_period=0.01), None)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (21,) and env.observation_space.shape == (21,)
    env.step(env.action_space.sample())
    assert timer.steps == 10


# --- settings and hyperparameters -----------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"algo": "a2c"}, "algo must be one of sac, td3, ppo"),
    ({"noise": 1.5}, "noise must be in"),
    ({"reference": "circle"}, "reference must be one of"),
    ({"control_period": 0.0025}, "control_period must be a multiple"),
    ({"duration": 0.0005}, "duration must be a multiple"),
    ({"residual": "lqr"}, "residual must be a registered controller name"),
    ({"action_scale": -1}, "action_scale"),
    ({"seed": -1}, "seed"),
])
def test_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrainSettings(**kwargs)


def test_settings_round_trip():
    settings = TrainSettings(algo="td3", noise=0.25, residual="ctc", control_period=0.01, hyperparams={"gamma": 0.98})
    assert TrainSettings.from_dict(json.loads(json.dumps(settings.to_dict()))) == settings
    assert settings.hold == 10 and settings.force_scale == 100.0 and TrainSettings().force_scale == 500.0
    assert TrainSettings(action_scale=200.0).force_scale == 200.0
    with pytest.raises(ValueError, match="unknown settings"):
        TrainSettings.from_dict({"algorithm": "sac"})


def test_parse_overrides():
    parsed = parse_overrides(["learning_rate=1e-3", "batch_size=128", "policy=MlpPolicy",
                              "policy_kwargs={'net_arch': [64, 64]}", "use_sde=True"])
    assert parsed == {"learning_rate": 1e-3, "batch_size": 128, "policy": "MlpPolicy",
                      "policy_kwargs": {"net_arch": [64, 64]}, "use_sde": True}
    assert isinstance(parsed["learning_rate"], float) and isinstance(parsed["batch_size"], int)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["learning_rate"])


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_hyperparams_file_is_valid_for_every_algorithm(algo):
    hp = resolve(algo, {"batch_size": 64})
    assert hp.n_timesteps > 0 and hp.n_envs >= 1 and hp.kwargs["batch_size"] == 64
    assert (hp.noise_type == "normal") == (algo == "td3")


def test_hyperparams_errors(tmp_path):
    with pytest.raises(ValueError, match=r"unknown hyperparameter\(s\) 'learning_rat' for sac; accepted: .*learning_rate"):
        resolve("sac", {"learning_rat": 1e-3})
    with pytest.raises(ValueError, match="n_timesteps must be an integer"):
        resolve("sac", {"n_timesteps": 0})
    with pytest.raises(ValueError, match="noise_type"):
        resolve("ppo", {"noise_type": "normal"})
    with pytest.raises(FileNotFoundError, match="no hyperparameter file"):
        resolve("sac", path=tmp_path / "none.yml")
    (tmp_path / "bad.yml").write_text("- a list\n")
    with pytest.raises(ValueError, match="bad.yml must map"):
        resolve("sac", path=tmp_path / "bad.yml")


# --- training and the model folder ----------------------------------------------------------

def test_training_writes_a_model_folder(sac_folder):
    for name in ("model.zip", "vecnormalize.pkl", "settings.json", "training.json", "evaluations.npz"):
        assert (sac_folder / name).is_file(), name
    record = json.loads((sac_folder / "settings.json").read_text())
    assert record["settings"]["duration"] == DURATION and record["num_timesteps"] == 300
    assert record["hyperparams"]["policy_kwargs"] == {"net_arch": [32, 32]}
    summary = json.loads((sac_folder / "training.json").read_text())
    assert 0 < summary["env_steps"] <= 300 * 5 and 0 < summary["env_share"] < 1
    assert summary["env_steps_per_s"] == pytest.approx(summary["env_steps"] / summary["wall_time_s"])


def test_checkpoints_and_best_are_model_folders(sac_folder, observation):
    for folder in (sac_folder / "best", sac_folder / "checkpoints" / "step_150", sac_folder / "checkpoints" / "step_300"):
        action, _ = controllers.make(f"rl:{folder}").predict(observation)
        assert action.shape == (3,) and np.all(np.isfinite(action))


def test_rl_controller_runs_an_episode(sac_folder):
    ctrl = controllers.make(f"rl:{sac_folder}")
    assert isinstance(ctrl, RLController) and not ctrl.uses_model and ctrl.hold == 5
    taus, errors = episode(ctrl, noise=0.25)
    assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= 500.0) and np.all(errors >= 0)
    for k in range(0, len(taus), 5):  # one learned action per 5 ms, held over its 5 env steps
        np.testing.assert_array_equal(taus[k:k + 5], np.repeat(taus[k:k + 1], len(taus[k:k + 5]), axis=0))
    assert ctrl.config()["algo"] == "sac" and ctrl.config()["path"] == str(sac_folder)


def test_rl_controller_in_the_evaluation_runner(sac_folder):
    runner = pytest.importorskip("evaluate.runner")
    record = runner.execute(runner.RunSpec(controller=f"rl:{sac_folder}", method=None, noise=0.25, seed=0,
                                           duration=DURATION), sac_folder.parent / "eval")
    assert record["status"] == "ok", record["error"]
    assert record["steps"] == 200 or record["terminated"]
    assert record["sae"] > 0


def test_deterministic_actions(sac_folder, observation):
    ctrl = controllers.make(f"rl:{sac_folder}")
    first, _ = ctrl.predict(observation)
    ctrl.reset()
    again, _ = ctrl.predict(observation)
    reloaded, _ = controllers.make(f"rl:{sac_folder / 'model.zip'}").predict(observation)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, reloaded)


def test_batched_predict(sac_folder, observation):
    ctrl = controllers.make(f"rl:{sac_folder}")
    batch = observation + np.linspace(0, 1e-3, 4)[:, None]
    actions, _ = ctrl.predict(batch)
    assert actions.shape == (4, 3)
    for row, obs in zip(actions, batch):
        ctrl.reset()
        np.testing.assert_allclose(row, ctrl.predict(obs)[0], rtol=0, atol=1e-3)  # float32 network, N


def test_hold_counter_and_reset(sac_folder, observation):
    ctrl = controllers.make(f"rl:{sac_folder}")
    calls = []

    def policy_action(obs):
        calls.append(len(calls))
        return np.full(3, 0.1 * len(calls))

    ctrl.policy_action = policy_action
    forces = [ctrl.predict(observation)[0][0] for _ in range(12)]
    assert len(calls) == 3  # at calls 0, 5 and 10
    np.testing.assert_allclose(forces, [50.0] * 5 + [100.0] * 5 + [150.0] * 2)
    ctrl.reset()
    assert ctrl.predict(observation)[0][0] == pytest.approx(200.0) and len(calls) == 4


# --- residual learning ----------------------------------------------------------------------

def test_residual_adds_the_base_action(pd_residual_folder, observation):
    ctrl = controllers.make(f"rl:{pd_residual_folder}")
    base, _ = controllers.make("pd").predict(observation)
    learned = ctrl.policy_action(observation)
    assert np.all(np.abs(learned) <= 1.0)
    np.testing.assert_allclose(ctrl.predict(observation)[0], base + 50.0 * learned, rtol=0, atol=1e-9)
    ctrl.reset()
    ctrl.policy_action = lambda obs: np.zeros(3)
    np.testing.assert_array_equal(ctrl.predict(observation)[0], base)  # zero learned action: exactly PD


@pytest.mark.filterwarnings("ignore::UserWarning")  # 0.2 s of data reaches few of the 16 rules
def test_residual_on_a_fuzzy_base(tmp_path, observation):
    out = tmp_path / "res-it2"
    train(TrainSettings(duration=DURATION, noise=0.25, residual="it2-fctc", hyperparams={**TINY, "n_timesteps": 60}),
          out, eval_freq=0, progress=False)
    assert (out / "base.npz").is_file()
    ctrl = controllers.make(f"rl:{out}")
    assert ctrl.agent.base.name == "it2-fctc" and ctrl.agent.base.training["training_noise"] == 0.25
    assert not ctrl.uses_model
    ctrl.policy_action = lambda obs: np.zeros(3)
    np.testing.assert_array_equal(ctrl.predict(observation)[0], ctrl.agent.base.predict(observation)[0])


def test_model_based_residual_needs_the_model(tmp_path, observation):
    out = tmp_path / "res-ctc"
    train(TrainSettings(duration=DURATION, residual="ctc", hyperparams={**TINY, "n_timesteps": 60}), out,
          eval_freq=0, progress=False)
    ctrl = controllers.make(f"rl:{out}")
    assert ctrl.uses_model
    with pytest.raises(ValueError, match="needs model"):
        ctrl.predict(observation)
    _, info = short_env(noise_level=0.25).reset(seed=1)
    ctrl.policy_action = lambda obs: np.array([1.0, 0.0, -0.5])
    expected = controllers.make("ctc").predict(observation, model=info["model"])[0] + [100.0, 0.0, -50.0]
    np.testing.assert_allclose(ctrl.predict(observation, model=info["model"])[0], expected, rtol=0, atol=1e-9)


# --- errors ---------------------------------------------------------------------------------

def test_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nothing")):
        controllers.make(f"rl:{tmp_path / 'nothing'}")


def test_incomplete_or_corrupt_folder(sac_folder, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(sac_folder, broken, ignore=shutil.ignore_patterns("best", "checkpoints"))
    (broken / "model.zip").unlink()
    with pytest.raises(FileNotFoundError, match=str(broken / "model.zip")):
        controllers.make(f"rl:{broken}")
    (broken / "model.zip").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match=str(broken / "model.zip")):
        controllers.make(f"rl:{broken}")
    shutil.copy(sac_folder / "model.zip", broken / "model.zip")
    (broken / "vecnormalize.pkl").write_bytes(b"\x80\x04garbage")
    with pytest.raises(ValueError, match=str(broken / "vecnormalize.pkl")):
        controllers.make(f"rl:{broken}")
    (broken / "settings.json").write_text("{not json")
    with pytest.raises(ValueError, match=str(broken / "settings.json")):
        controllers.make(f"rl:{broken}")
    (broken / "settings.json").unlink()
    with pytest.raises(FileNotFoundError, match=str(broken / "settings.json")):
        controllers.make(f"rl:{broken}")
    (tmp_path / "weights.bin").write_bytes(b"x")
    with pytest.raises(ValueError, match="weights.bin is not an RL model folder"):
        controllers.make(f"rl:{tmp_path / 'weights.bin'}")


def test_without_stable_baselines3(monkeypatch, sac_folder, tmp_path):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import stable_baselines3 -> ImportError
    with pytest.raises(ImportError, match=r"pip install torch==2\.13\.0 && pip install -e \"\.\[rl\]\"") as exc:
        controllers.make(f"rl:{sac_folder}")
    assert INSTALL_HINT in str(exc.value)
    with pytest.raises(ImportError, match="rl' extra"):
        train(TrainSettings(duration=DURATION, hyperparams=TINY), tmp_path / "x", progress=False)


def test_no_rl_imports_outside_controllers_rl():
    code = """
import importlib, pkgutil, sys
import psp3_gym, controllers, evaluate
for pkg in (psp3_gym, controllers, evaluate):
    for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        # the SB3 callbacks (imported by train() only) and command-line entry points
        if mod.name != "controllers.rl.callbacks" and not mod.name.endswith("__main__"):
            importlib.import_module(mod.name)
heavy = sorted(m for m in ("torch", "stable_baselines3") if m in sys.modules)
assert not heavy, heavy
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    assert result.returncode == 0, result.stderr[-2000:]


# --- command line ---------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--algo", "a2c"], "invalid choice: 'a2c'"),
    (["--residual", "lqr"], "invalid choice: 'lqr'"),
    (["--noise", "2"], "noise must be in [0, 1]"),
    (["--reference", "circle"], "reference must be one of"),
    (["--control-period", "0.0025"], "control_period must be a multiple"),
    (["--hyperparams", "learning_rat=1e-3"], "unknown hyperparameter(s) 'learning_rat'"),
    (["--hyperparams", "batch_size"], "KEY=VALUE"),
    (["--timesteps", "0"], "n_timesteps must be an integer >= 1"),
    (["--eval-freq", "-5"], "--eval-freq must be >= 0"),
])
def test_cli_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_bad_argument_exit_status_of_the_process():
    result = subprocess.run([sys.executable, "-m", "controllers.rl.train", "--algo", "a2c"], capture_output=True,
                            text=True)
    assert result.returncode == 2 and "--algo" in result.stderr and "sac" in result.stderr


def test_cli_trains_ppo(tmp_path, capsys):
    out = tmp_path / "ppo"
    assert main(["--algo", "ppo", "--duration", str(DURATION), "--control-period", "0.01", "--timesteps", "64",
                 "--hyperparams", "n_envs=2", "n_steps=32", "batch_size=32", "n_epochs=1",
                 "--eval-freq", "32", "--no-progress", "--out", str(out)]) == 0
    assert "env steps/s" in capsys.readouterr().out
    ctrl = controllers.make(f"rl:{out}")
    assert ctrl.hold == 10 and ctrl.agent.settings.algo == "ppo"
    taus, _ = episode(ctrl)
    assert taus.shape[1] == 3


def test_td3_trains(tmp_path, observation):
    out = tmp_path / "td3"
    train(TrainSettings(algo="td3", duration=DURATION, hyperparams={**TINY, "n_timesteps": 80}), out, eval_freq=0,
          progress=False)
    a, _ = controllers.make(f"rl:{out}").predict(observation)
    b, _ = controllers.make(f"rl:{out}").predict(observation)
    np.testing.assert_array_equal(a, b)
