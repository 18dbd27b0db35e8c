"""Stable-Baselines3 callbacks of ``psp3-train``: a tqdm progress bar, model-folder
snapshots and the periodic evaluation.

Imports Stable-Baselines3: import this module only once :func:`controllers.rl.require_sb3` succeeded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from controllers.rl.evaluation import Episodes


class ProgressBar(BaseCallback):
    """A tqdm bar over the policy steps of ``model.learn`` (tqdm only, no ``rich`` needed).

    Args:
        total: policy steps the run will take.
        disable: hide the bar.
    """

    def __init__(self, total: int, disable: bool = False):
        super().__init__()
        self.total, self.disable = total, disable
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, unit="step", desc="training", disable=self.disable)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class SaveFolder(BaseCallback):
    """Every ``every`` calls, write a complete model folder (loadable as ``rl:PATH``).

    Used as the checkpoint callback (``every`` policy steps, per env) and as an
    ``EvalCallback``'s ``callback_on_new_best`` (``every=1``: on each new best).

    Args:
        save: writes the folder of the current model; gets the folder's path.
        folder: the path for the current step count, e.g. ``lambda steps: out / f"step_{steps}"``.
        every: calls between saves, >= 1.
    """

    def __init__(self, save: Callable[[Path], object], folder: Callable[[int], Path], every: int = 1):
        super().__init__()
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every!r}")
        self.save, self.folder, self.every = save, folder, every

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.save(self.folder(self.num_timesteps))
        return True


class WallClockLimit(BaseCallback):
    """Stop learning once ``seconds`` of wall time have passed since training started.

    Args:
        seconds: the budget, s, > 0.
    """

    def __init__(self, seconds: float):
        super().__init__()
        if not (np.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds must be a finite number > 0, got {seconds!r}")
        self.seconds = float(seconds)
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        return time.perf_counter() - self._start < self.seconds


class Evaluation(BaseCallback):
    """Evaluate the deterministic policy at the start of training, every ``every`` policy
    steps (or seconds, with ``by_time``) and at the end (after the last update); each
    evaluation appends a row to :attr:`rows` (the columns of
    :data:`controllers.rl.curves.COLUMNS`) and calls ``on_row(rows)``; ``on_best()`` is
    called when an evaluation beats all earlier ones (fewer crashed episodes, then a lower mean SAE).
    Each evaluation's mean tip error (mm) and mean SAE (m) are also logged as the scalars
    ``eval/mean_tip_error_mm`` and ``eval/sae_m`` at the policy step count (TensorBoard,
    if the model logs there).

    Args:
        evaluate: runs the evaluation episodes of the current policy.
        every: policy steps between evaluations, >= 1.
        total: policy steps of the run (the end's evaluation comes after its last update).
        env_steps: the training env's count of 1 ms env steps so far.
        on_row: gets the rows after each evaluation (to write the curve).
        on_best: saves the best policy.
        by_time: count ``every`` and ``total`` in seconds of training wall time (the
            evaluations' own time left out) instead of policy steps, and stop learning at
            ``total``: a budget that is the same for every run whatever its cost per step.
    """

    def __init__(self, evaluate: Callable[[], Episodes], every: float, total: float, env_steps: Callable[[], int],
                 on_row: Callable[[list[dict]], object], on_best: Callable[[], object], by_time: bool = False):
        super().__init__()
        if not every >= (1e-9 if by_time else 1):
            raise ValueError(f"every must be {'> 0 s' if by_time else '>= 1 policy step'}, got {every!r}")
        self.evaluate, self.every, self.total, self.env_steps = evaluate, every, total, env_steps
        self.on_row, self.on_best, self.by_time = on_row, on_best, by_time
        self.rows: list[dict] = []
        self.seconds = 0.0
        """Wall time spent evaluating, s."""
        self._start = 0.0
        self._next = 0
        self._best: tuple[int, float] | None = None

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._run()

    def training_seconds(self) -> float:
        """Wall time since training started, without the evaluations', s."""
        return time.perf_counter() - self._start - self.seconds

    def _position(self) -> float:
        return self.training_seconds() if self.by_time else self.num_timesteps

    def _on_step(self) -> bool:
        position = self._position()
        if self.by_time and position >= self.total:
            return False
        if self._next <= position < self.total:
            self._run()
        return True

    def _on_training_end(self) -> None:
        self._run()

    def _run(self) -> None:
        position = self._position()
        start = time.perf_counter()
        episodes = self.evaluate()
        self.seconds += time.perf_counter() - start
        row = {"policy_steps": int(self.num_timesteps), "env_steps": int(self.env_steps()),
               "wall_time_s": round(time.perf_counter() - self._start, 3),
               "sae_m": float(np.mean(episodes.sae)), "mean_tip_error_mm": float(np.mean(episodes.mean_tip_error_mm)),
               "max_episode_error_mm": float(np.max(episodes.mean_tip_error_mm)),
               "crashed": int(np.sum(episodes.terminated)), "episodes": len(episodes.sae),
               "steps_mean": float(np.mean(episodes.steps))}
        self.rows.append(row)
        self.logger.record("eval/mean_tip_error_mm", row["mean_tip_error_mm"])
        self.logger.record("eval/sae_m", row["sae_m"])
        self.logger.dump(self.num_timesteps)
        self._next = position + self.every
        self.on_row(self.rows)
        score = (row["crashed"], row["sae_m"])
        if self._best is None or score < self._best:
            self._best = score
            self.on_best()
