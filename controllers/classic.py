"""The classical controllers of the paper's Table 1: PD and computed-torque control (CTC)."""

from __future__ import annotations

import numpy as np

from controllers.base import Controller, split_observation


def _check_gain(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite gain >= 0, got {value!r}")
    return value


class PDController(Controller):
    """Joint-space PD: ``tau = Kp e + Kd de``, ``e = q_ref - q``; no model, no gravity term.

    Args:
        kp: proportional gain, N/m (paper: 1000).
        kd: derivative gain, N s/m (paper: 100).
    """

    name = "pd"

    def __init__(self, kp: float = 1000.0, kd: float = 100.0):
        self.kp, self.kd = _check_gain("kp", kp), _check_gain("kd", kd)

    def _act(self, observation, model):
        q, dq, q_ref, dq_ref, _ = split_observation(observation)
        return self.kp * (q_ref - q) + self.kd * (dq_ref - dq)

    def config(self) -> dict:
        return {"name": self.name, "kp": self.kp, "kd": self.kd}


def servo_acceleration(observation, kp: float, kd: float):
    """The CTC servo law (Eq. 15) ``tau' = ddq_ref + Kd de + Kp e`` (m/s^2), and ``dq``."""
    q, dq, q_ref, dq_ref, ddq_ref = split_observation(observation)
    return ddq_ref + kd * (dq_ref - dq) + kp * (q_ref - q), dq


def _matvec(A, x):
    """``A @ x`` for (3, 3) @ (3,) or batched (N, 3, 3) @ (N, 3)."""
    return (A @ x[..., None])[..., 0]


class CTCController(Controller):
    """Computed-torque control (Eq. 13-15): ``tau = M tau' + C dq + G`` with the env's noisy model.

    Args:
        kp: servo proportional gain, 1/s^2 (paper: 100).
        kd: servo derivative gain, 1/s (paper: 10).
    """

    name = "ctc"
    uses_model = True

    def __init__(self, kp: float = 100.0, kd: float = 10.0):
        self.kp, self.kd = _check_gain("kp", kp), _check_gain("kd", kd)

    def _act(self, observation, model):
        servo, dq = servo_acceleration(observation, self.kp, self.kd)
        return _matvec(model["M"], servo) + _matvec(model["C"], dq) + model["G"]

    def config(self) -> dict:
        return {"name": self.name, "kp": self.kp, "kd": self.kd}
