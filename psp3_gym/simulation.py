"""The PSP3 tracking task for N robots at once: the engine behind both environments.

:class:`PSP3Env` runs it with ``N = 1``, :class:`PSP3VectorEnv` with ``N = num_envs``;
every step is one batched, compiled model evaluation whatever ``N`` is.
"""

from __future__ import annotations

import numpy as np

from psp3_gym.noise import perturb_model
from psp3_gym.params import RobotParams
from psp3_gym.references import HarmonicReference, make_reference
from psp3_gym.robot import PSP3Robot

OBS_SIZE = 15
"""Observation layout: ``q[0:3], dq[3:6], q_ref[6:9], dq_ref[9:12], ddq_ref[12:15]``."""


def _check_range(name: str, value, low: float, high: float, *, low_open: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in {'(' if low_open else '['}{low}, {high}], got {value!r}") from None
    below = value <= low if low_open else value < low
    if not np.isfinite(value) or below or value > high:
        raise ValueError(f"{name} must be in {'(' if low_open else '['}{low}, {high}], got {value!r}")
    return value


class BatchSimulation:
    """``num_envs`` independent episodes of the PSP3 task (arguments as in :class:`PSP3Env`)."""

    def __init__(self, num_envs: int = 1, *, noise_level: float = 0.0,
                 reference: str | HarmonicReference = "ellipse", dt: float = 1e-3, force_limit: float = 500.0,
                 substeps: int = 1, force_penalty: float = 0.01, initial_error: float = 0.0,
                 robot_params: RobotParams | None = None):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.noise_level = _check_range("noise_level", noise_level, 0.0, 1.0)
        self.dt = _check_range("dt", dt, 0.0, 0.1, low_open=True)
        self.force_limit = _check_range("force_limit", force_limit, 0.0, 1e6, low_open=True)
        if not isinstance(substeps, (int, np.integer)) or not 1 <= substeps <= 1000:
            raise ValueError(f"substeps must be an integer in [1, 1000], got {substeps!r}")
        self.substeps = int(substeps)
        self.force_penalty = _check_range("force_penalty", force_penalty, 0.0, 1e6)
        self.initial_error = _check_range("initial_error", initial_error, 0.0, 0.02)
        self.robot = PSP3Robot(robot_params)
        self.reference = make_reference(reference, self.robot)
        self.trajectory = self.reference.joint_trajectory(self.robot, self.dt)
        self.max_steps = len(self.trajectory.t) - 1
        n = self.num_envs
        self.q = np.zeros((n, 3))
        self.dq = np.zeros((n, 3))
        self.step_index = np.zeros(n, dtype=np.int64)
        self.M, self.C, self.G = np.zeros((n, 3, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3))
        self.tip = np.zeros((n, 3))

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        """Put the episodes selected by ``mask`` (all by default) on the start of the reference,
        each joint displaced by ``U[-initial_error, initial_error]`` m."""
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if idx.size == 0:
            return
        traj = self.trajectory
        q = np.repeat(traj.q[:1], idx.size, axis=0)
        if self.initial_error > 0:
            q = q + rng.uniform(-self.initial_error, self.initial_error, size=q.shape)
        dq = np.repeat(traj.dq[:1], idx.size, axis=0)
        self.q[idx], self.dq[idx] = q, dq
        self.step_index[idx] = 0
        self.M[idx], self.C[idx], self.G[idx] = self.robot.dynamics(q, dq)
        self.tip[idx] = self.robot.tool_tip(q)

    def observation(self) -> np.ndarray:
        """(N, 15) observations (layout in :data:`OBS_SIZE`)."""
        traj, k = self.trajectory, self.step_index
        return np.concatenate([self.q, self.dq, traj.q[k], traj.dq[k], traj.ddq[k]], axis=1)

    def info(self, rng: np.random.Generator) -> dict:
        """Noisy model (Eq. 17, drawn from ``rng``) at the current state, and the tip error."""
        M, C, G = perturb_model(self.M, self.C, self.G, self.noise_level, rng)
        tip_ref = self.trajectory.tip[self.step_index]
        return {
            "model": {"M": M, "C": C, "G": G},
            "tip": self.tip.copy(),
            "tip_ref": tip_ref,
            "tip_error": np.linalg.norm(self.tip - tip_ref, axis=1),
            "time": self.trajectory.t[self.step_index],
        }

    def step(self, action: np.ndarray, active: np.ndarray | None = None):
        """Apply forces ``action`` (N, 3), clipped to the force limit, for one control period.

        ``active`` selects the episodes that move (all by default). Returns
        ``(reward, terminated, truncated, force_term, tip_term, tau)`` for every episode.
        """
        tau = np.asarray(action, dtype=np.float64).reshape(self.num_envs, 3)
        tau = np.clip(np.where(np.isfinite(tau), tau, 0.0), -self.force_limit, self.force_limit)
        res = self.robot.step(self.q, self.dq, tau, self.dt, self.substeps, (self.M, self.C, self.G))
        stepping = np.ones(self.num_envs, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if res.ok.all() and stepping.all():
            self.q, self.dq, self.M, self.C, self.G, self.tip = res.q, res.dq, res.M, res.C, res.G, res.tip
        else:
            finite = (np.isfinite(res.q).all(axis=1) & np.isfinite(res.dq).all(axis=1)
                      & np.isfinite(res.M).all(axis=(1, 2)) & np.isfinite(res.C).all(axis=(1, 2)))
            update = stepping & finite  # a non-finite state is not taken: the last finite one stays
            self.q[update], self.dq[update] = res.q[update], res.dq[update]
            self.M[update], self.C[update], self.G[update] = res.M[update], res.C[update], res.G[update]
            self.tip[update] = res.tip[update]
        self.step_index[stepping] += 1
        tip_error = np.linalg.norm(self.tip - self.trajectory.tip[self.step_index], axis=1)
        tip_term = -tip_error / 1e-3
        force_term = -self.force_penalty * np.sum((tau / self.force_limit) ** 2, axis=1)
        terminated = stepping & ~res.ok
        truncated = stepping & (self.step_index >= self.max_steps) & ~terminated
        return tip_term + force_term, terminated, truncated, force_term, tip_term, tau
