"""``PSP3-v0``: tool-tip tracking with a 3-PSP parallel robot under model uncertainty."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from psp3_gym.params import RobotParams
from psp3_gym.references import HarmonicReference
from psp3_gym.simulation import OBS_SIZE, BatchSimulation


def _single(info: dict) -> dict:
    """Row 0 of every array in a batched info dict (nested dicts included)."""
    return {k: _single(v) if isinstance(v, dict) else v[0] for k, v in info.items()}


class PSP3Env(gym.Env):
    """
    ## Description
    A 3-PSP parallel robot (three vertical prismatic actuators, spherical joints and a
    star-shaped moving platform sliding through them) must move its tool tip along a
    reference path. The plant is the exact natural-orthogonal-complement model of
    ``DESIGN.md`` (integrated with RK4); model-based controllers are only given a noisy
    copy of its matrices, ``info["model"]``, per the paper's Eq. 17.

    ## Action Space
    ``Box(-force_limit, force_limit, (3,), float64)``: the actuator forces in N.
    Actions outside the bounds are clipped; non-finite entries are replaced by 0.

    ## Observation Space
    ``Box(-inf, inf, (15,), float64)``:

    | Num | Observation                               | Unit   |
    |-----|-------------------------------------------|--------|
    | 0-2 | joint positions ``q``                     | m      |
    | 3-5 | joint velocities ``dq``                   | m/s    |
    | 6-8 | reference joint positions ``q_ref``       | m      |
    | 9-11 | reference joint velocities ``dq_ref``    | m/s    |
    | 12-14 | reference joint accelerations ``ddq_ref`` | m/s^2 |

    ## Info
    ``model``: dict of the noisy ``M`` (3x3, kg), ``C`` (3x3, kg/s), ``G`` (3, N) at the
    observed state, redrawn every step from the env's ``np_random`` — the only model a
    controller may use. ``tip``, ``tip_ref`` (m), ``tip_error`` (m), ``time`` (s); after a
    step also ``tau`` (applied forces, N) and the reward terms ``reward_tip`` and
    ``reward_force``.

    ## Rewards
    ``reward = reward_tip + reward_force`` with ``reward_tip = -tip_error / 1 mm`` and
    ``reward_force = -force_penalty * sum((tau / force_limit)^2)``.

    ## Starting State
    On the reference at ``t = 0`` (position and velocity), each joint displaced by
    ``U[-initial_error, initial_error]`` m.

    ## Episode End
    Terminated when the state leaves the workspace (guide strokes, arm length, the
    singularity margin) or stops being finite; then the last finite state is returned,
    never a NaN. Truncated at the end of the reference (4000 steps for the default ellipse).

    ## Arguments
    - ``noise_level``: alpha of Eq. 17, in [0, 1] (default 0).
    - ``reference``: ``"ellipse"`` (default, the paper's), ``"figure-eight"``,
      ``"random"``/``"random-SEED"`` or a :class:`HarmonicReference`.
    - ``dt``: control period in s, in (0, 0.1] (default 1e-3); must divide the reference duration.
    - ``force_limit``: actuator force bound in N, in (0, 1e6] (default 500).
    - ``substeps``: RK4 steps per control period, in [1, 1000] (default 1).
    - ``force_penalty``: weight of the force term of the reward, in [0, 1e6] (default 0.01).
    - ``initial_error``: largest initial joint displacement in m, in [0, 0.02] (default 0).
    - ``robot_params``: a :class:`RobotParams` (default: the paper's Table A1).
    - ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, noise_level: float = 0.0, reference: str | HarmonicReference = "ellipse",
                 dt: float = 1e-3, force_limit: float = 500.0, substeps: int = 1, force_penalty: float = 0.01,
                 initial_error: float = 0.0, robot_params: RobotParams | None = None,
                 render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.sim = BatchSimulation(1, noise_level=noise_level, reference=reference, dt=dt, force_limit=force_limit,
                                   substeps=substeps, force_penalty=force_penalty, initial_error=initial_error,
                                   robot_params=robot_params)
        self.robot = self.sim.robot
        self.render_mode = render_mode
        limit = self.sim.force_limit
        self.action_space = spaces.Box(-limit, limit, shape=(3,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float64)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.sim.reset(self.np_random)
        if self._renderer is not None:
            self._renderer.clear_trace()
        return self.sim.observation()[0], _single(self.sim.info(self.np_random))

    def step(self, action):
        reward, terminated, truncated, force_term, tip_term, tau = self.sim.step(np.asarray(action)[None])
        info = _single(self.sim.info(self.np_random))
        info.update(tau=tau[0], reward_tip=float(tip_term[0]), reward_force=float(force_term[0]))
        if self.render_mode == "human":
            self.render()
        return self.sim.observation()[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() needs a render_mode, e.g. gym.make("PSP3-v0", render_mode="rgb_array")')
            return None
        if self._renderer is None:
            from psp3_gym.rendering import Renderer
            self._renderer = Renderer(self.robot, self.sim.trajectory.tip, human=self.render_mode == "human")
        return self._renderer.draw(self.sim.q[0], self.sim.tip[0])

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
