"""The interface every controller of the zoo follows (Stable-Baselines3's ``predict`` style)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from psp3_gym.simulation import OBS_SIZE


def split_observation(observation: np.ndarray):
    """``(q, dq, q_ref, dq_ref, ddq_ref)`` views of a (15,) or (N, 15) observation (m, m/s, m/s^2)."""
    obs = np.asarray(observation, dtype=np.float64)
    if obs.shape[-1] != OBS_SIZE or obs.ndim not in (1, 2):
        raise ValueError(f"observation must have shape ({OBS_SIZE},) or (N, {OBS_SIZE}), got {obs.shape}")
    return obs[..., 0:3], obs[..., 3:6], obs[..., 6:9], obs[..., 9:12], obs[..., 12:15]


class Controller(ABC):
    """A policy-like agent for ``PSP3-v0``.

    Driven like a Stable-Baselines3 model: ``reset()`` at the start of an episode, then
    ``action, state = predict(observation, model=info["model"])`` every step. Works on
    one observation (15,) or a batch (N, 15). Model-based controllers (``uses_model``)
    need ``model``, the env's noisy ``{"M", "C", "G"}``; they never see the exact plant.
    """

    #: registry name
    name: str = ""
    #: whether ``predict`` needs ``model=info["model"]``
    uses_model: bool = False

    def reset(self) -> None:
        """Forget any per-episode state (none by default)."""

    @abstractmethod
    def _act(self, observation: np.ndarray, model: dict | None) -> np.ndarray:
        """Actuator forces (N) for a (15,) or (N, 15) observation."""

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True,
                *, model: dict | None = None) -> tuple[np.ndarray, None]:
        """Actuator forces (N) for ``observation``; ``state`` is unused (no recurrence) and
        returned as ``None``, as Stable-Baselines3 does for feed-forward policies."""
        if self.uses_model and model is None:
            raise ValueError(f"controller {self.name!r} needs model=info['model'] (the env's noisy M, C, G)")
        return self._act(observation, model), None

    def config(self) -> dict:
        """Parameters that define this controller (for results files)."""
        return {"name": self.name}
