"""A trained policy as a zoo controller: ``controllers.make("rl:PATH")``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.base import Controller
from controllers.rl.storage import SavedAgent, load_agent
from controllers.rl.task import ForceMap, tracking_features


class RLController(Controller):
    """A policy trained by ``psp3-train``, driven at the env's 1 ms period.

    ``predict`` takes the raw env observation (15,) or a batch (N, 15) of episodes run in
    lockstep (reset together, stepped together) and, as the training env
    (:class:`~controllers.rl.vec_env.TrackingVecEnv`) did:

    1. every ``hold`` calls (the policy's control period over the env's 1 ms; the count
       restarts in :meth:`reset` and is shared by the rows of a batch), computes the
       learned action: :func:`tracking_features`, the saved ``VecNormalize`` statistics,
       the deterministic policy; in between, the last learned action is held;
    2. returns the forces of the :class:`ForceMap`: ``base + scale * action`` (N), with the
       residual base controller, if any, acting on every call (on ``model=info["model"]``
       if it is model-based).

    Row ``i`` of a batch gets exactly the forces of a one-episode loop on row ``i``: the
    network is evaluated one row at a time, because float32 matrix products batched over
    rows differ from single-row ones in the last bits.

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
    def load(cls, path: str | Path) -> RLController:
        """The policy in the model folder ``path`` (errors: :func:`controllers.rl.storage.load_agent`)."""
        return cls(load_agent(path))

    def reset(self) -> None:
        """Start new episodes: the next call computes a fresh learned action."""
        self._calls = 0
        self._action = None
        self.force_map.reset()

    def policy_action(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic learned action in ``[-1, 1]^3`` for a (15,) or (N, 15) observation."""
        features = tracking_features(observation)
        if self.agent.normalizer is not None:
            features = self.agent.normalizer.normalize_obs(features)
        predict = self.agent.model.predict
        if features.ndim == 1:
            return np.asarray(predict(features, deterministic=True)[0], dtype=np.float64)
        return np.array([predict(row, deterministic=True)[0] for row in features], dtype=np.float64)

    def _act(self, observation, model):
        batch = np.shape(observation)[:-1]
        if self._action is not None and self._action.shape[:-1] != batch:
            raise ValueError(f"observation batch {batch} differs from the episode's {self._action.shape[:-1]}: "
                             f"call reset() before driving other episodes")
        if self._calls % self.hold == 0:
            self._action = self.policy_action(observation)
        self._calls += 1
        return self.force_map(self._action, observation, model)

    def config(self) -> dict:
        settings = self.agent.settings
        return {"name": self.name, "path": str(self.agent.folder), "fingerprint": self.agent.fingerprint,
                "algo": settings.algo, "control_period": settings.control_period, "hold": self.hold,
                "residual": settings.residual, "force_scale": settings.force_scale,
                "num_timesteps": self.agent.record.get("num_timesteps"), "settings": settings.to_dict()}
