"""The interface every controller of the zoo follows (Stable-Baselines3's ``predict`` style)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path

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
    need ``model``, the env's noisy nominal ``{"M", "C", "G"}``; no controller ever sees
    the plant.

    What a controller declares, so that no code needs to know it by name:

    - ``uses_model``: ``predict`` needs ``model=info["model"]``;
    - ``requires_fit``: :meth:`fit` must run before ``predict``; such a controller can be
      written with :meth:`save` and read back with :meth:`load`;
    - ``methods``: the rule-learning variants ``make(name, method=m)`` accepts (empty for
      controllers without one).
    """

    #: registry name
    name: str = ""
    #: whether ``predict`` needs ``model=info["model"]``
    uses_model: bool = False
    #: whether :meth:`fit` must be called before ``predict``
    requires_fit: bool = False
    #: the values of the ``method`` constructor argument, if it has one
    methods: tuple[str, ...] = ()

    def reset(self) -> None:
        """Forget any per-episode state (none by default)."""

    def fit(self, reference="ellipse", training_noise: float = 0.0, seed: int = 0):
        """Learn from the nominal model on ``reference`` with Eq. 17 training noise of level
        ``training_noise`` (seeded by ``seed``); returns a report or None. A no-op unless
        ``requires_fit``."""
        return None

    def save(self, path: str | Path) -> Path:
        """Write the fitted controller to ``path``; only controllers that ``requires_fit``."""
        raise NotImplementedError(f"controller {self.name!r} has nothing to save (it learns nothing)")

    @classmethod
    def load(cls, path: str | Path) -> "Controller":
        """Read a controller written by :meth:`save`."""
        raise NotImplementedError(f"{cls.__name__} cannot be loaded from a file")

    @classmethod
    def stack(cls, controllers: Sequence["Controller"]) -> "Controller":
        """One controller whose ``predict`` on an (N, 15) batch acts, on row ``i``, as
        ``controllers[i]`` would (the episodes of several seeds run as one batch).

        The default serves controllers that all have the same :meth:`config` and no
        per-row state: the first one. Controllers whose instances differ (fitted ones)
        override it. ValueError if the controllers cannot be stacked.
        """
        first = controllers[0]
        if any(c.config() != first.config() for c in controllers[1:]):
            raise ValueError(f"controllers {first.name!r} with different settings cannot be stacked")
        return first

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
        """Parameters that define this controller (for results files and run keys)."""
        return {"name": self.name}
