"""Adaptive computed torque (Slotine and Li, 1987): the inertial parameters estimated online
from the tracking error (docs/design.md, "Controllers built for uncertainty").

With ``e = q_ref - q``, ``dq_r = dq_ref + Lambda e``, ``s = dq_r - dq`` and the regressor
``Y = Y(q, dq, dq_r, ddq_r)`` of the nominal robot (:mod:`psp3_gym._regressor`):

    tau = Y theta_hat + K_D s,      d theta_hat / dt = Gamma Y^T s

(the textbook's ``-Gamma Y^T s~`` with its ``s~ = dq - dq_r = -s``), integrated once per
control period and projected onto ``theta_hat >= theta_min`` (positive masses and inertia
scales, a payload >= 0). ``V = s^T M s / 2 + (theta_hat - theta)^T Gamma^-1 (theta_hat - theta) / 2``
then decreases as ``-s^T K_D s`` because ``Md - 2C`` is skew-symmetric; the box projection
keeps that for a diagonal ``Gamma``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from controllers.base import Controller
from controllers.sliding_mode import sliding_variables
from psp3_gym._kernels import JIT, geometry_of
from psp3_gym._regressor import THETA_SIZE, rbody_of, regressor
from psp3_gym.robot import PSP3Robot
from psp3_gym.validation import vector

MIN_FRACTION = 0.05
"""Default lower bound of each mass and inertia scale estimate, as a fraction of its nominal value."""


class AdaptiveGains(NamedTuple):
    """``lam`` (1/s) and ``kd`` (N s/m) per joint, ``gamma`` and ``low`` per parameter, ``dt`` (s)."""

    lam: tuple
    kd: tuple
    gamma: tuple
    low: tuple
    dt: float


@njit(**JIT)
def adaptive_gains_of(p):
    return AdaptiveGains((p[0], p[1], p[2]), (p[3], p[4], p[5]), (p[6], p[7], p[8], p[9], p[10], p[11]),
                         (p[12], p[13], p[14], p[15], p[16], p[17]), p[18])


@njit(**JIT)
def _adaptive_law(obs, theta, geometry, rbody, packed):
    """Forces (N, 3) from the estimates ``theta`` (N, 6), which then advance one period in place."""
    geo, rb, p = geometry_of(geometry), rbody_of(rbody), adaptive_gains_of(packed)
    tau = np.empty((obs.shape[0], 3))
    for n in range(obs.shape[0]):
        o = obs[n]
        s, v, a = sliding_variables(o, p.lam)
        cols = regressor((o[0], o[1], o[2]), (o[3], o[4], o[5]), v, a, geo, rb)
        th = theta[n]
        for i in range(3):
            f = p.kd[i] * s[i]
            for j in range(THETA_SIZE):
                f += cols[j][i] * th[j]
            tau[n, i] = f
        for j in range(THETA_SIZE):
            c = cols[j]
            th[j] = max(th[j] + p.dt * p.gamma[j] * (c[0] * s[0] + c[1] * s[1] + c[2] * s[2]), p.low[j])
    return tau


class AdaptiveCTC(Controller):
    """Slotine-Li adaptive computed torque (module docstring). Starts every episode from the
    nominal ``theta`` (:attr:`psp3_gym.robot.PSP3Robot.theta`); never reads the plant nor the
    env's noisy model: it evaluates the nominal robot's regressor at the measured state.

    Args:
        lam: ``Lambda`` per joint, 1/s, > 0 (default 40).
        kd: ``K_D`` per joint, N s/m, > 0 (default 2000).
        gamma: ``Gamma``, adaptation gain per parameter (block, S-joint part and star mass
            in kg^2/(N s), inertia scales in 1/(N s), payload in kg^2/(N s)), >= 0
            (default 100, 10, 100, 1, 0.1, 100).
        theta_min: lower bound of each estimate (default 5 % of the nominal masses and inertia
            scales, a payload of 0), >= 0.
    """

    name = "adaptive-ctc"
    state_size = THETA_SIZE

    def __init__(self, lam=40.0, kd=2000.0, gamma=(100.0, 10.0, 100.0, 1.0, 0.1, 100.0), theta_min=None):
        self._robot = PSP3Robot()
        self.lam = vector("lam", lam, 3, 0.0, low_open=True)
        self.kd = vector("kd", kd, 3, 0.0, low_open=True)
        self.gamma = vector("gamma", gamma, THETA_SIZE, 0.0)
        nominal = self._robot.theta
        low = MIN_FRACTION * nominal if theta_min is None else theta_min
        self.theta_min = vector("theta_min", low, THETA_SIZE, 0.0)

    def initial_state(self) -> np.ndarray:
        """The nominal parameters, clipped to ``theta_min``."""
        return np.maximum(self._robot.theta, self.theta_min)

    @property
    def theta_hat(self) -> np.ndarray | None:
        """The current estimates, (N, 6) (one row per batch row; a copy), or None before the first step."""
        return None if self._rows is None else self._rows.copy()

    def _act(self, observation, model):
        single = observation.ndim == 1
        obs = observation[None] if single else observation
        packed = np.concatenate([self.lam, self.kd, self.gamma, self.theta_min, [self.control_period]])
        tau = _adaptive_law(obs, self.row_state(len(obs)), self._robot.geometry, self._robot.rbody, packed)
        return tau[0] if single else tau

    def config(self) -> dict:
        return {"name": self.name, "lam": self.lam.tolist(), "kd": self.kd.tolist(), "gamma": self.gamma.tolist(),
                "theta_min": self.theta_min.tolist()}
