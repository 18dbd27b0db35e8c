"""The classical controllers of the paper's Table 1: PD and computed-torque control (CTC),
and PD with gravity compensation (docs/design.md, section 3)."""

from __future__ import annotations

import numpy as np
from numba import njit

from controllers.base import Controller
from psp3_gym._kernels import JIT
from psp3_gym.validation import number


@njit(**JIT)
def _pd_law(obs, kp, kd):
    """PD forces (N, 3) for observations obs (N, 15)."""
    tau = np.empty((obs.shape[0], 3))
    for n in range(obs.shape[0]):
        o = obs[n]
        for i in range(3):
            tau[n, i] = kp * (o[6 + i] - o[i]) + kd * (o[9 + i] - o[3 + i])
    return tau


@njit(**JIT)
def _pd_gravity_law(obs, G, kp, kd):
    """PD-G forces (N, 3) for observations obs (N, 15) and gravity forces G (N, 3)."""
    tau = np.empty((obs.shape[0], 3))
    for n in range(obs.shape[0]):
        o = obs[n]
        for i in range(3):
            tau[n, i] = G[n, i] + kp * (o[6 + i] - o[i]) - kd * o[3 + i]
    return tau


class PDController(Controller):
    """Joint-space PD: ``tau = Kp e + Kd de``, ``e = q_ref - q``; no model, no gravity term.

    Args:
        kp: proportional gain, N/m (paper: 1000), >= 0.
        kd: derivative gain, N s/m (paper: 100), >= 0.
    """

    name = "pd"

    def __init__(self, kp: float = 1000.0, kd: float = 100.0):
        self.kp, self.kd = number("kp", kp, 0.0), number("kd", kd, 0.0)

    def _act(self, observation, model):
        if observation.ndim == 1:
            return _pd_law(observation[None], self.kp, self.kd)[0]
        return _pd_law(observation, self.kp, self.kd)

    def config(self) -> dict:
        return {"name": self.name, "kp": self.kp, "kd": self.kd}


class PDGravityController(PDController):
    """PD with gravity compensation from the env's (noisy) model and damping on the measured
    velocity: ``tau = G + Kp (q_ref - q) - Kd dq``.

    Args:
        kp: proportional gain, N/m (default 1000, the paper's PD gain), >= 0.
        kd: damping gain, N s/m (default 100), >= 0.
    """

    name = "pd-g"
    uses_model = True

    def _act(self, observation, model):
        if observation.ndim == 1:
            return _pd_gravity_law(observation[None], model["G"][None], self.kp, self.kd)[0]
        return _pd_gravity_law(observation, model["G"], self.kp, self.kd)


@njit(**JIT)
def _ctc_row(o, M, C, G, kp, kd, tau):
    """Eq. 13-15 for one observation o (15,): tau (3,) = M tau' + C dq + G."""
    s0 = o[12] + kd * (o[9] - o[3]) + kp * (o[6] - o[0])
    s1 = o[13] + kd * (o[10] - o[4]) + kp * (o[7] - o[1])
    s2 = o[14] + kd * (o[11] - o[5]) + kp * (o[8] - o[2])
    for i in range(3):
        tau[i] = ((M[i, 0] * s0 + M[i, 1] * s1 + M[i, 2] * s2)
                  + (C[i, 0] * o[3] + C[i, 1] * o[4] + C[i, 2] * o[5]) + G[i])


@njit(**JIT)
def _ctc_one(o, M, C, G, kp, kd):
    tau = np.empty(3)
    _ctc_row(o, M, C, G, kp, kd, tau)
    return tau


@njit(**JIT)
def _ctc_batch(obs, M, C, G, kp, kd):
    tau = np.empty((obs.shape[0], 3))
    for n in range(obs.shape[0]):
        _ctc_row(obs[n], M[n], C[n], G[n], kp, kd, tau[n])
    return tau


class CTCController(Controller):
    """Computed-torque control (Eq. 13-15): ``tau = M tau' + C dq + G`` with the env's noisy
    model, servo law ``tau' = ddq_ref + Kd (dq_ref - dq) + Kp (q_ref - q)``.

    Args:
        kp: servo proportional gain, 1/s^2 (paper: 100), >= 0.
        kd: servo derivative gain, 1/s (paper: 10), >= 0.
    """

    name = "ctc"
    uses_model = True

    def __init__(self, kp: float = 100.0, kd: float = 10.0):
        self.kp, self.kd = number("kp", kp, 0.0), number("kd", kd, 0.0)

    def _act(self, observation, model):
        law = _ctc_one if observation.ndim == 1 else _ctc_batch
        return law(observation, model["M"], model["C"], model["G"], self.kp, self.kd)

    def config(self) -> dict:
        return {"name": self.name, "kp": self.kp, "kd": self.kd}
