"""Stable-Baselines3 callbacks of ``psp3-train``: a tqdm progress bar and model-folder snapshots.

Imports Stable-Baselines3: import this module only once :func:`controllers.rl.require_sb3` succeeded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm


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
