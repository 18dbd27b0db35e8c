"""A trained policy as a zoo controller: ``controllers.make("rl:PATH")``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.base import Controller
from controllers.rl.storage import SavedAgent, load_agent
from controllers.rl.wrappers import ForceMap, tracking_features


class RLController(Controller):
    """A policy trained by ``psp3-train``, driven at the env's 1 ms period.

    ``predict`` takes the raw env observation (15,) or a batch (N, 15) and, as the
    training stack of :mod:`controllers.rl.wrappers` did:

    1. every ``hold`` calls (the policy's control period over the env's 1 ms; the count
       restarts in :meth:`reset`), computes the learned action: :func:`tracking_features`,
       the saved ``VecNormalize`` statistics, the deterministic policy; in between, the
       last learned action is held;
    2. returns the forces of the :class:`ForceMap`: ``base + scale * action`` (N), with the
       residual base controller, if any, acting on every call (on ``model=info["model"]``
       if it is model-based).

    Use :meth:`load` (or ``controllers.make("rl:PATH")``) to build one.

    Args:
        agent: a loaded model folder.
    """

    def __init__(self, agent: SavedAgent):
        self.agent = agent
        self.name = f"rl:{agent.folder}"
        self.hold = agent.settings.hold
        self.force_map = ForceMap(agent.settings.force_scale, agent.base)
        self._calls = 0
        self._action: np.ndarray | None = None

    @property
    def uses_model(self) -> bool:  # type: ignore[override]
        """Whether the residual base needs ``model=info["model"]``."""
        return self.agent.base is not None and self.agent.base.uses_model

    @classmethod
    def load(cls, path: str | Path) -> "RLController":
        """The policy in the model folder ``path`` (errors: :func:`controllers.rl.storage.load_agent`)."""
        return cls(load_agent(path))

    def reset(self) -> None:
        """Start a new episode: the next call computes a fresh learned action."""
        self._calls = 0
        self._action = None
        self.force_map.reset()

    def policy_action(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic learned action in ``[-1, 1]^3`` for a (15,) or (N, 15) observation."""
        features = tracking_features(observation)
        if self.agent.normalizer is not None:
            features = self.agent.normalizer.normalize_obs(features)
        action, _ = self.agent.model.predict(features, deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def _act(self, observation, model):
        if self._calls % self.hold == 0:
            self._action = self.policy_action(observation)
        self._calls += 1
        return self.force_map(self._action, observation, model)

    def config(self) -> dict:
        settings = self.agent.settings
        return {"name": self.name, "path": str(self.agent.folder), "algo": settings.algo,
                "control_period": settings.control_period, "hold": self.hold, "residual": settings.residual,
                "force_scale": settings.force_scale, "num_timesteps": self.agent.record.get("num_timesteps"),
                "settings": settings.to_dict()}
