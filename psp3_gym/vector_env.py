"""NumPy-batched vector version of ``PSP3-v0`` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from psp3_gym.params import RobotParams
from psp3_gym.references import HarmonicReference
from psp3_gym.simulation import OBS_SIZE, BatchSimulation


class PSP3VectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~psp3_gym.env.PSP3Env` advanced by one batched model
    evaluation per step. Arguments, spaces, rewards and episode ends are those of
    :class:`~psp3_gym.env.PSP3Env`; every info entry gains a leading ``num_envs`` axis.
    Episodes auto-reset on the step after they end (``AutoresetMode.NEXT_STEP``): that step
    returns the reset observation with reward 0. No rendering.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, noise_level: float = 0.0, reference: str | HarmonicReference = "ellipse",
                 dt: float = 1e-3, force_limit: float = 500.0, substeps: int = 1, force_penalty: float = 0.01,
                 initial_error: float = 0.0, robot_params: RobotParams | None = None, render_mode: str | None = None):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None for the vector env, got {render_mode!r}")
        self.sim = BatchSimulation(num_envs, noise_level=noise_level, reference=reference, dt=dt,
                                   force_limit=force_limit, substeps=substeps, force_penalty=force_penalty,
                                   initial_error=initial_error, robot_params=robot_params)
        self.robot = self.sim.robot
        self.num_envs = self.sim.num_envs
        self.render_mode = None
        limit = self.sim.force_limit
        self.single_action_space = spaces.Box(-limit, limit, shape=(3,), dtype=np.float64)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._done = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.sim.reset(self.np_random)
        self._done[:] = False
        return self.sim.observation(), self.sim.info(self.np_random)

    def step(self, actions):
        reward, terminated, truncated, force_term, tip_term, tau = self.sim.step(actions, active=~self._done)
        restart = self._done.copy()
        self.sim.reset(self.np_random, restart)
        for array in (reward, force_term, tip_term):
            array[restart] = 0.0
        self._done = terminated | truncated
        info = self.sim.info(self.np_random)
        info.update(tau=tau, reward_tip=tip_term, reward_force=force_term)
        return self.sim.observation(), reward, terminated, truncated, info
