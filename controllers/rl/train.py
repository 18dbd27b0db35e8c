"""Train SAC, TD3 or PPO on ``PSP3-v0``: ``psp3-train`` / ``python -m controllers.rl.train``.

Example::

    psp3-train --algo sac --noise 0.25 --timesteps 100000 --out results/rl/sac
    psp3-train --residual it2-fctc --noise 0.25 --hyperparams learning_rate=1e-3 batch_size=128

The output folder is a model folder (:mod:`controllers.rl.storage`) that
``controllers.make("rl:FOLDER")`` loads, plus ``training.json`` (steps, wall time,
throughput), ``evaluations.npz`` (periodic evaluations), ``best/`` (the model folder of
the best periodic evaluation) and ``checkpoints/step_N/`` (model folders).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from controllers.registry import available
from controllers.rl import require_sb3
from controllers.rl.hyperparams import Hyperparams, parse_overrides, resolve
from controllers.rl.settings import ALGORITHMS, TrainSettings, algorithm_class, make_base, make_env

EVAL_SEED_OFFSET = 10_000
"""The evaluation env is seeded ``seed + EVAL_SEED_OFFSET``."""


def _action_noise(hyperparams: Hyperparams):
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    if hyperparams.noise_type is None:
        return None
    noise = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}[hyperparams.noise_type]
    return noise(mean=np.zeros(3), sigma=hyperparams.noise_std * np.ones(3))


def train(settings: TrainSettings, out: str | Path, *, eval_freq: int = 20_000, eval_episodes: int = 1,
          checkpoint_freq: int = 0, progress: bool = True, verbose: int = 0, threads: int = 1) -> dict[str, Any]:
    """Train a policy as ``settings`` say and write its model folder to ``out``.

    Args:
        settings: the run.
        out: output folder (created; files of an earlier run there are overwritten).
        eval_freq: policy steps between evaluations of the deterministic policy on a
            separate env (``eval_episodes`` episodes; the best is written to ``out/best``);
            0 disables them.
        eval_episodes: episodes per evaluation.
        checkpoint_freq: policy steps between checkpoints ``out/checkpoints/step_N``; 0 disables them.
        progress: show a progress bar.
        verbose: Stable-Baselines3 verbosity (0, 1 or 2).
        threads: torch threads (``torch.set_num_threads``); one is the fastest for these
            small networks on a 2-core machine, and does not stall when the cores are shared.

    Returns:
        The training summary also written to ``out/training.json``: ``policy_steps``,
        ``env_steps`` (1 ms env steps), ``wall_time_s`` (of ``learn``, periodic evaluations
        included), ``env_time_s`` (inside the training envs' ``step``/``reset``),
        ``env_share`` (their ratio), ``env_steps_per_s`` and ``policy_steps_per_s``.
    """
    require_sb3()
    import torch
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from controllers.rl.callbacks import ProgressBar, SaveFolder
    from controllers.rl.storage import save_agent

    torch.set_num_threads(threads)
    out = Path(out)
    hyperparams = resolve(settings.algo, settings.hyperparams, settings.hyperparams_file)
    base = make_base(settings)
    timers = []

    def training_env():
        env, timer = make_env(settings, base)
        timers.append(timer)
        return Monitor(env)

    venv = DummyVecEnv([training_env] * hyperparams.n_envs)
    venv.seed(settings.seed)
    if hyperparams.normalize is not None:
        norm = {"gamma": hyperparams.kwargs.get("gamma", 0.99), **hyperparams.normalize}
        venv = VecNormalize(venv, **norm)
    noise = {} if settings.algo == "ppo" else {"action_noise": _action_noise(hyperparams)}
    model = algorithm_class(settings.algo)(env=venv, seed=settings.seed, verbose=verbose, device="cpu",
                                           **noise, **copy.deepcopy(hyperparams.kwargs))

    def save(folder: Path) -> Path:
        return save_agent(folder, model, model.get_vec_normalize_env(), settings, hyperparams, base)

    n_envs = hyperparams.n_envs
    callbacks = [ProgressBar(hyperparams.n_timesteps, disable=not progress)]
    if eval_freq > 0:
        eval_env = DummyVecEnv([lambda: Monitor(make_env(settings, base)[0])])
        eval_env.seed(settings.seed + EVAL_SEED_OFFSET)
        if hyperparams.normalize is not None:
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
        best = SaveFolder(save, lambda steps: out / "best")
        callbacks.append(EvalCallback(eval_env, callback_on_new_best=best, n_eval_episodes=eval_episodes,
                                      eval_freq=max(eval_freq // n_envs, 1), log_path=str(out),
                                      deterministic=True, verbose=verbose))
    if checkpoint_freq > 0:
        callbacks.append(SaveFolder(save, lambda steps: out / "checkpoints" / f"step_{steps}",
                                    every=max(checkpoint_freq // n_envs, 1)))

    start = time.perf_counter()
    model.learn(total_timesteps=hyperparams.n_timesteps, callback=callbacks)
    wall = time.perf_counter() - start
    save(out)
    env_time, env_steps = sum(t.seconds for t in timers), sum(t.steps for t in timers)
    summary = {"policy_steps": int(model.num_timesteps), "env_steps": int(env_steps), "wall_time_s": wall,
               "env_time_s": env_time, "env_share": env_time / wall, "env_steps_per_s": env_steps / wall,
               "policy_steps_per_s": model.num_timesteps / wall}
    (out / "training.json").write_text(json.dumps(summary, indent=2))
    return summary


def build_parser() -> argparse.ArgumentParser:
    """The ``psp3-train`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="psp3-train", description="Train a Stable-Baselines3 policy (or a residual on a zoo controller) "
                                       "on PSP3-v0 and write a model folder for controllers.make('rl:PATH').")
    d = TrainSettings()
    parser.add_argument("--algo", choices=ALGORITHMS, default=d.algo, help="algorithm (default: %(default)s)")
    parser.add_argument("--noise", type=float, default=d.noise,
                        help="Eq. 17 model noise alpha of the training env, in [0, 1] (default: %(default)s)")
    parser.add_argument("--reference", default=d.reference,
                        help="ellipse, figure-eight, random or random-SEED (default: %(default)s)")
    parser.add_argument("--duration", type=float, default=None,
                        help="reference length in s, a multiple of 1 ms (default: the reference's, 4 s)")
    parser.add_argument("--initial-error", type=float, default=d.initial_error,
                        help="largest initial joint displacement of a training episode, m, in [0, 0.02] "
                             "(default: %(default)s)")
    parser.add_argument("--control-period", type=float, default=d.control_period,
                        help="policy control period in s, a multiple of the env's 1 ms (default: %(default)s)")
    parser.add_argument("--residual", choices=[n for n in available() if not n.endswith(":PATH")], default=None,
                        help="learn a correction on top of this zoo controller (default: none)")
    parser.add_argument("--action-scale", type=float, default=None,
                        help="force of a unit learned action, N (default: the 500 N force limit, "
                             "or 100 N in residual mode)")
    parser.add_argument("--termination-penalty", type=float, default=d.termination_penalty,
                        help="on leaving the workspace, reward subtracted per remaining policy step "
                             "(default: %(default)g, i.e. a 100 mm error until the end)")
    parser.add_argument("--seed", type=int, default=d.seed, help="seed (default: %(default)s)")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="policy steps to train for (shortcut for --hyperparams n_timesteps=N)")
    parser.add_argument("--hyperparams", nargs="+", default=[], metavar="KEY=VALUE",
                        help="override entries of the hyperparameter file, e.g. learning_rate=1e-3 batch_size=128")
    parser.add_argument("--hyperparams-file", default=None, help="hyperparameter file (default: the package's)")
    parser.add_argument("--out", default=None, help="output folder (default: results/rl/<algo>[-res-<base>]-<reference>-a<noise>-s<seed>)")
    parser.add_argument("--eval-freq", type=int, default=20_000,
                        help="policy steps between evaluations, 0 for none (default: %(default)s)")
    parser.add_argument("--eval-episodes", type=int, default=1, help="episodes per evaluation (default: %(default)s)")
    parser.add_argument("--checkpoint-freq", type=int, default=0,
                        help="policy steps between checkpoints, 0 for none (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument("--verbose", type=int, choices=(0, 1, 2), default=0, help="Stable-Baselines3 verbosity")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``psp3-train``; bad arguments exit with status 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("eval_freq", "checkpoint_freq"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    for name in ("eval_episodes", "threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    try:
        overrides = parse_overrides(args.hyperparams)
        if args.timesteps is not None:
            overrides["n_timesteps"] = args.timesteps
        settings = TrainSettings(algo=args.algo, noise=args.noise, reference=args.reference, duration=args.duration,
                                 initial_error=args.initial_error, control_period=args.control_period,
                                 residual=args.residual, action_scale=args.action_scale,
                                 termination_penalty=args.termination_penalty, seed=args.seed,
                                 hyperparams=overrides, hyperparams_file=args.hyperparams_file)
    except ValueError as exc:
        parser.error(f"{exc}")
    try:
        resolve(settings.algo, settings.hyperparams, settings.hyperparams_file)
    except ImportError as exc:
        parser.exit(1, f"psp3-train: {exc}\n")
    except (ValueError, FileNotFoundError) as exc:
        parser.error(f"{exc}")
    out = Path(args.out) if args.out else Path("results") / "rl" / settings.tag
    summary = train(settings, out, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
                    checkpoint_freq=args.checkpoint_freq, progress=not args.no_progress, verbose=args.verbose,
                    threads=args.threads)
    print(f"model folder: {out}  (evaluate with controllers.make('rl:{out}'))")
    print(f"{summary['policy_steps']} policy steps, {summary['env_steps']} env steps in {summary['wall_time_s']:.1f} s: "
          f"{summary['env_steps_per_s']:.0f} env steps/s, {100 * summary['env_share']:.1f} % of the time in the env")
    return 0


if __name__ == "__main__":
    sys.exit(main())
