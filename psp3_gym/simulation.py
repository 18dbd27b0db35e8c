"""The PSP3 tracking task for N robots at once: the engine behind both environments.

:class:`PSP3Env` runs it with ``N = 1``, :class:`PSP3VectorEnv` with ``N = num_envs``;
every step is one compiled call (:func:`psp3_gym._task.advance`) whatever ``N`` is.

Two robots take part (``docs/design.md``, "Structural uncertainty"):

- the **nominal model** (``robot_params``): what every controller is told. The
  references are computed with it, and ``info["model"]`` is its ``M, C, G`` at the
  observed state with Eq. 17 noise;
- the **plant** (``plant_params``, ``payload``, ``model_error``): what is integrated. By
  default it is the nominal model. With ``model_error = beta > 0`` each episode draws
  its own plant: each of the masses and inertias in :data:`UNCERTAIN_FIELDS` is the
  plant's value times ``1 + beta r``, ``r ~ U[-1, 1]``. ``info["plant"]`` reports it
  (for analysis; a controller must not use it).

Randomness comes from one generator per copy, in this order: at a reset the plant draw
(5 values, if ``beta > 0``), then the initial joint error (3, if ``initial_error > 0``);
at every reset and step the Eq. 17 draw (21, if ``noise_level > 0``). A copy seeded
``s`` therefore replays a single env seeded ``s`` bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from psp3_gym import _task
from psp3_gym._rng import Generators
from psp3_gym.params import UNCERTAIN_FIELDS, RobotParams
from psp3_gym.references import HarmonicReference, make_reference
from psp3_gym.robot import PSP3Robot, pack_body
from psp3_gym.validation import integer, number

OBS_SIZE = 15
"""Observation layout: ``q[0:3], dq[3:6], q_ref[6:9], dq_ref[9:12], ddq_ref[12:15]``."""

PLANT_KEYS = ("block_mass", "sjoint_part_mass", "star_mass", "sjoint_inertia", "star_inertia", "payload", "factors")
"""Entries of ``info["plant"]``: the plant's masses (kg) and inertias (kg m^2), its tool-tip
payload (kg) and the factors ``1 + beta r`` of :data:`UNCERTAIN_FIELDS` drawn for the episode."""


class BatchSimulation:
    """``num_envs`` independent episodes of the PSP3 task (arguments as in :class:`PSP3Env`)."""

    def __init__(self, num_envs: int = 1, *, noise_level: float = 0.0,
                 reference: str | HarmonicReference = "ellipse", dt: float = 1e-3, force_limit: float = 500.0,
                 substeps: int = 1, force_penalty: float = 0.01, initial_error: float = 0.0,
                 robot_params: RobotParams | None = None, plant_params: RobotParams | None = None,
                 payload: float = 0.0, model_error: float = 0.0):
        self.num_envs = integer("num_envs", num_envs, 1)
        self.noise_level = number("noise_level", noise_level, 0.0, 1.0)
        self.dt = number("dt", dt, 0.0, 0.1, low_open=True)
        self.force_limit = number("force_limit", force_limit, 0.0, 1e6, low_open=True)
        self.substeps = integer("substeps", substeps, 1, 1000)
        self.force_penalty = number("force_penalty", force_penalty, 0.0, 1e6)
        self.initial_error = number("initial_error", initial_error, 0.0, 0.02)
        self.payload = number("payload", payload, 0.0, 1e3)
        self.model_error = number("model_error", model_error, 0.0, 0.5)
        for name, params in (("robot_params", robot_params), ("plant_params", plant_params)):
            if params is not None and not isinstance(params, RobotParams):
                raise ValueError(f"{name} must be a RobotParams (or None), got {type(params).__name__}")
        self.robot = PSP3Robot(robot_params)
        """The nominal model: what the controllers are told."""
        self.plant_robot = PSP3Robot(plant_params if plant_params is not None else self.robot.params, self.payload)
        """The plant before any per-episode draw (its geometry and limits hold for every copy)."""
        self.reference = make_reference(reference, self.robot)
        self.trajectory = self.reference.joint_trajectory(self.robot, self.dt)
        self.max_steps = len(self.trajectory.t) - 1
        traj = self.trajectory
        self._reference = np.ascontiguousarray(np.hstack([traj.tip, traj.q, traj.dq, traj.ddq]))
        self._start = np.concatenate([traj.q[0], traj.dq[0]])
        self._task = np.array([self.dt, self.force_limit, self.force_penalty, self.noise_level])
        n = self.num_envs
        self.state = np.zeros((n, 6))
        """Plant state per copy: ``q`` (m), ``dq`` (m/s)."""
        self.plant_model = np.zeros((n, _task.MODEL_SIZE))
        self.tip = np.zeros((n, 3))
        """The plant's tool tip per copy, m."""
        self.step_index = np.zeros(n, dtype=np.int64)
        self.factors = np.ones((n, len(UNCERTAIN_FIELDS)))
        """Per copy, the factors of :data:`UNCERTAIN_FIELDS` drawn for its episode."""
        self.bodies = np.repeat(self.plant_robot.body, n, axis=0)
        self._values = _plant_values(self.plant_robot.params)
        self.mismatch = self._differs()
        self._generators: Generators | None = None
        self._starts = np.zeros((n, 6))
        self.obs = np.zeros((n, OBS_SIZE))
        """The last observation per copy (layout of :data:`OBS_SIZE`)."""
        self.model = np.zeros((n, _task.MODEL_SIZE))
        """The last noisy nominal model per copy (layout of :data:`psp3_gym._task.MODEL_SIZE`)."""
        self.tau = np.zeros((n, 3))
        self.rewards = np.zeros((n, 3))
        self.tip_error = np.zeros(n)
        self.ended = np.zeros((n, 2), dtype=bool)
        self.plant_info = self._plant_info()

    def _differs(self) -> bool:
        """Whether any copy's plant differs from the nominal model."""
        return not (np.array_equal(self.plant_robot.geometry, self.robot.geometry)
                    and bool(np.all(self.bodies == self.robot.body)))

    def _plant_info(self) -> dict:
        values = self._values * np.repeat(self.factors, [1, 1, 1, 3, 3], axis=1)
        info = {"block_mass": values[:, 0], "sjoint_part_mass": values[:, 1], "star_mass": values[:, 2],
                "sjoint_inertia": values[:, 3:6], "star_inertia": values[:, 6:9],
                "payload": np.full(self.num_envs, self.payload), "factors": self.factors.copy()}
        for value in info.values():
            value.setflags(write=False)
        return info

    def _advance(self, actions, rngs: Sequence[np.random.Generator], active: np.ndarray, restart: np.ndarray):
        if restart.any():
            self._draw_restarts(rngs, restart)
        if self._generators is None or not self._generators.same(rngs):
            self._generators = Generators(rngs)
        plant = self.plant_robot
        _task.advance(self.state, self.plant_model, self.tip, self.step_index, actions, active, restart, self._starts,
                      plant.geometry, self.bodies, plant.limits, self.robot.geometry, self.robot.body, self.mismatch,
                      self._reference, self._task, self.substeps, self._generators.addresses, self.obs, self.model, self.tau,
                      self.rewards, self.tip_error, self.ended)

    def _draw_restarts(self, rngs: Sequence[np.random.Generator], restart: np.ndarray) -> None:
        """The reset draws of the ``restart`` copies: plant factors, then the initial joint error."""
        for k in np.flatnonzero(restart):
            rng = rngs[k]
            if self.model_error > 0:
                self.factors[k] = 1.0 + self.model_error * rng.uniform(-1.0, 1.0, len(UNCERTAIN_FIELDS))
            self._starts[k] = self._start
            if self.initial_error > 0:
                self._starts[k, 0:3] = self._start[0:3] + rng.uniform(-self.initial_error, self.initial_error, 3)
        if self.model_error > 0:
            self.bodies[restart] = pack_body_rows(self.plant_robot.params, self.factors[restart], self.payload)
            self.mismatch = self._differs()
            self.plant_info = self._plant_info()

    def reset(self, rngs: Sequence[np.random.Generator], mask: np.ndarray | None = None) -> None:
        """Put the copies selected by ``mask`` (all by default) on the start of the reference,
        each with its own plant draw and initial joint error (``rngs[k]`` for copy ``k``)."""
        restart = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self._advance(self.tau, rngs, np.zeros(self.num_envs, dtype=bool), restart)

    def step(self, actions: np.ndarray, rngs: Sequence[np.random.Generator], active: np.ndarray,
             restart: np.ndarray) -> None:
        """Apply forces ``actions`` (N, 3) (:func:`check_actions`) for one control period to the
        ``active`` copies and restart the ``restart`` copies (two disjoint (N,) bool masks).
        Results are in :attr:`obs`, :attr:`model`, :attr:`tau`, :attr:`rewards`,
        :attr:`tip_error` and :attr:`ended` (the rows of the other copies keep their values)."""
        self._advance(actions, rngs, active, restart)

    def info(self, index: np.ndarray | slice = slice(None)) -> dict:
        """The info of the copies ``index`` (all by default), each entry with a leading copy axis:
        the noisy ``model``, ``tip``, ``tip_ref``, ``tip_error``, ``time`` and ``plant``."""
        m = self.model[index].copy()
        lead = m.shape[:-1]
        steps = self.step_index[index]
        return {"model": {"M": m[..., 0:9].reshape((*lead, 3, 3)), "C": m[..., 9:18].reshape((*lead, 3, 3)),
                          "G": m[..., 18:21].copy()},
                "tip": self.tip[index].copy(), "tip_ref": self.trajectory.tip[steps].copy(),
                "tip_error": self.tip_error[index].copy(), "time": self.trajectory.t[steps],
                "plant": {k: v[index].copy() for k, v in self.plant_info.items()}}


def check_actions(actions, num_envs: int | None) -> np.ndarray:
    """``actions`` as a C-contiguous float64 (N, 3) array of forces (N); ``num_envs`` None means
    one action of shape (3,). ValueError unless they are real numbers of that shape."""
    shape = (3,) if num_envs is None else (num_envs, 3)
    array = np.asarray(actions)
    if array.shape != shape or array.dtype.kind not in "fiu":
        raise ValueError(f"actions must be real forces (N) of shape {shape}, got "
                         f"{array.dtype} of shape {array.shape}" if num_envs is not None else
                         f"action must be real forces (N) of shape (3,), got {array.dtype} of shape {array.shape}")
    return np.ascontiguousarray(array, dtype=np.float64).reshape(-1, 3)


def _plant_values(params: RobotParams) -> np.ndarray:
    """(1, 9): block, S-joint part and star masses, S-joint and star inertias of ``params``."""
    return np.array([[params.block_mass, params.sjoint_part_mass, params.star_mass, *params.sjoint_inertia,
                      *params.star_inertia]])


def pack_body_rows(params: RobotParams, factors: np.ndarray, payload: float) -> np.ndarray:
    """Kernel ``bodies`` rows (K, 7) of ``params`` with :data:`UNCERTAIN_FIELDS` scaled by ``factors`` (K, 5)."""
    return np.concatenate([pack_body(params.scaled(f), payload) for f in factors])
