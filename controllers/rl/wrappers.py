"""``PSP3-v0`` as a learning agent sees it: scaled actions, a longer control period,
tracking-error features, a crash penalty, and a timer of the env's own work.

The training stack (built by :func:`controllers.rl.settings.make_env`), innermost first:

1. ``PSP3Env`` at its 1 ms period (the evaluation period);
2. :class:`StepTimer`: wall time spent inside the env;
3. :class:`ForceAction`: learned action in ``[-1, 1]^3`` -> forces in N through a
   :class:`ForceMap` (``base + scale * a``; the base controller, if any, acts every 1 ms);
4. :class:`HoldAction`: one learned action is held for ``repeat`` env steps (the
   policy's control period), the reward is their mean;
5. :class:`TerminationPenalty`: leaving the workspace costs the rest of the episode at a poor rate;
6. :class:`TrackingFeatures`: the observation gains the tracking errors.

:class:`~controllers.rl.agent.RLController` applies the same :func:`tracking_features`,
:class:`ForceMap` and hold at evaluation, so training and evaluation see one task.
"""

from __future__ import annotations

import time
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.base import Controller, split_observation
from psp3_gym.simulation import OBS_SIZE

FEATURE_SIZE = OBS_SIZE + 6
"""Size of :func:`tracking_features`: the observation, ``q_ref - q`` and ``dq_ref - dq``."""


def tracking_features(observation: np.ndarray) -> np.ndarray:
    """The (15,) or (N, 15) env observation followed by the joint errors ``q_ref - q`` (m)
    and ``dq_ref - dq`` (m/s): (21,) or (N, 21).

    The errors are about 1e-4 of the joint positions; given only ``q`` and ``q_ref`` a
    network (after per-feature normalisation) would have to subtract two nearly equal inputs.
    """
    obs = np.asarray(observation, dtype=np.float64)
    q, dq, q_ref, dq_ref, _ = split_observation(obs)
    return np.concatenate([obs, q_ref - q, dq_ref - dq], axis=-1)


class ForceMap:
    """Actuator forces (N) from a learned action ``a`` in ``[-1, 1]^3``:
    ``tau = base(observation, model) + scale * clip(a, -1, 1)``.

    Without a base it is a plain rescaling (``scale`` = the env's force limit); with one
    (residual learning) the policy learns a bounded correction of ``scale`` N at most.

    Args:
        scale: force of a unit action, N.
        base: zoo controller the learned action is added to, or None.
    """

    def __init__(self, scale: float, base: Controller | None = None):
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a finite force > 0 N, got {scale!r}")
        self.scale = float(scale)
        self.base = base

    def reset(self) -> None:
        """Reset the base controller (start of an episode)."""
        if self.base is not None:
            self.base.reset()

    def __call__(self, action: np.ndarray, observation: np.ndarray, model: dict | None = None) -> np.ndarray:
        """Forces (N) for ``action`` (3,) or (N, 3) at ``observation`` (15,) or (N, 15);
        ``model`` is the env's noisy ``info["model"]`` for a model-based base."""
        learned = self.scale * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self.base is None:
            return learned
        base_action, _ = self.base.predict(observation, model=model)
        return base_action + learned


class StepTimer(gym.Wrapper):
    """Counts the env's steps and the wall time (s) spent in its ``step`` and ``reset``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.seconds = 0.0
        self.steps = 0

    def reset(self, **kwargs):
        start = time.perf_counter()
        result = self.env.reset(**kwargs)
        self.seconds += time.perf_counter() - start
        return result

    def step(self, action):
        start = time.perf_counter()
        result = self.env.step(action)
        self.seconds += time.perf_counter() - start
        self.steps += 1
        return result


class ForceAction(gym.Wrapper):
    """Action space ``Box(-1, 1, (3,))`` mapped to forces by a :class:`ForceMap`.

    A base controller is given the observation and ``info["model"]`` the env returned
    with it (the model of the previous step), exactly as in an evaluation loop.
    """

    def __init__(self, env: gym.Env, force_map: ForceMap):
        super().__init__(env)
        self.force_map = force_map
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._observation: np.ndarray | None = None
        self._model: dict | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.force_map.reset()
        self._observation, self._model = obs, info["model"]
        return obs, info

    def step(self, action):
        if self._observation is None:
            raise RuntimeError("call reset() before step()")
        tau = self.force_map(action, self._observation, self._model)
        obs, reward, terminated, truncated, info = self.env.step(tau)
        self._observation, self._model = obs, info["model"]
        return obs, reward, terminated, truncated, info


class HoldAction(gym.Wrapper):
    """Hold each action for ``repeat`` env steps: the policy's control period is
    ``repeat`` times the env's. The reward is the mean of the held steps' rewards (so its
    scale does not depend on ``repeat``); a held action stops early when the episode ends,
    and the last step's observation and info are returned.

    Args:
        repeat: env steps per action, >= 1.
    """

    def __init__(self, env: gym.Env, repeat: int):
        super().__init__(env)
        if not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
        self.repeat = int(repeat)

    def step(self, action):
        total = 0.0
        for done_steps in range(1, self.repeat + 1):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total / done_steps, terminated, truncated, info


class TerminationPenalty(gym.Wrapper):
    """On the step that leaves the workspace, charge the rest of the episode at ``rate``:
    the reward is lowered by ``rate`` times the policy steps left until the end of the
    reference.

    The env's reward is negative (``-tip_error / 1 mm`` per step), so without it ending an
    episode early would pay. With it a crash scores like tracking with a ``rate`` mm tip
    error until the end: the default 100 is worse than the PD's gravity sag (about 85 mm),
    so any policy that stays in the workspace with that accuracy has a higher return,
    discounted or not (the periodic evaluation ranks models by the undiscounted one).

    Args:
        rate: reward per remaining policy step subtracted on termination, >= 0.
        hold: env steps per policy step (the :class:`HoldAction` below this wrapper).
    """

    def __init__(self, env: gym.Env, rate: float, hold: int = 1):
        super().__init__(env)
        if not (np.isfinite(rate) and rate >= 0):
            raise ValueError(f"rate must be a finite number >= 0, got {rate!r}")
        self.rate, self.hold = float(rate), int(hold)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            sim = self.env.unwrapped.sim
            reward = float(reward) - self.rate * np.ceil((sim.max_steps - sim.step_index[0]) / self.hold)
        return obs, reward, terminated, truncated, info


class TrackingFeatures(gym.ObservationWrapper):
    """Observation ``Box(-inf, inf, (21,))``: :func:`tracking_features` of the env's."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(FEATURE_SIZE,), dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return tracking_features(observation)


__all__ = ["FEATURE_SIZE", "tracking_features", "ForceMap", "StepTimer", "ForceAction", "HoldAction",
           "TerminationPenalty", "TrackingFeatures"]
