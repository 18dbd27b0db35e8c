"""Sliding-mode computed torque with a boundary layer, its gain derived from a bound on the
model mismatch (docs/design.md, "Controllers built for uncertainty").

With ``e = q_ref - q``, the reference velocity ``dq_r = dq_ref + Lambda e`` and the sliding
variable ``s = dq_r - dq = de + Lambda e``:

    tau = M ddq_r + C dq_r + G + K sat(s / phi)      (M, C, G: the env's noisy nominal model)

``K_i = eta + beta_bound sum_{j<5} |Y_ij| theta_j + payload_bound |Y_i5|``, with ``Y`` the
regressor at ``(q, dq, dq_r, ddq_r)`` and ``theta`` the nominal parameters, bounds
``|[Y (theta_plant - theta)]_i|`` for every plant whose five masses and inertias are within
``+-beta_bound`` of the nominal ones and whose payload is at most ``payload_bound`` kg;
then ``d/dt (s^T M s / 2) <= -eta |s|_1`` outside the layer ``|s_i| <= phi_i``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from controllers.base import Controller
from psp3_gym._kernels import JIT, geometry_of
from psp3_gym._regressor import THETA_SIZE, rbody_of, regressor
from psp3_gym.robot import PSP3Robot
from psp3_gym.validation import number, vector


@njit(**JIT)
def sliding_variables(o, lam):
    """``s``, ``dq_r`` and ``ddq_r`` (3-tuples: m/s, m/s, m/s^2) of observation ``o`` (15,)
    for the diagonal ``lam`` (3-tuple, 1/s)."""
    e = (o[6] - o[0], o[7] - o[1], o[8] - o[2])
    de = (o[9] - o[3], o[10] - o[4], o[11] - o[5])
    s = (de[0] + lam[0] * e[0], de[1] + lam[1] * e[1], de[2] + lam[2] * e[2])
    v = (o[9] + lam[0] * e[0], o[10] + lam[1] * e[1], o[11] + lam[2] * e[2])
    a = (o[12] + lam[0] * de[0], o[13] + lam[1] * de[1], o[14] + lam[2] * de[2])
    return s, v, a


class SlidingGains(NamedTuple):
    """``lam`` (1/s) and ``phi`` (m/s) per joint; ``eta`` (N); ``beta`` (1), ``payload`` (kg): the
    mismatch bound; ``theta``: the nominal parameters."""

    lam: tuple
    phi: tuple
    eta: float
    beta: float
    payload: float
    theta: tuple


@njit(**JIT)
def sliding_gains_of(p):
    return SlidingGains((p[0], p[1], p[2]), (p[3], p[4], p[5]), p[6], p[7], p[8],
                        (p[9], p[10], p[11], p[12], p[13], p[14]))


@njit(**JIT)
def _sat(x):
    return min(max(x, -1.0), 1.0)


@njit(**JIT)
def _smc_law(obs, M, C, G, geometry, rbody, packed, K):
    """Forces (N, 3); the switching gains ``K`` (N, 3) used are written in place."""
    geo, rb, p = geometry_of(geometry), rbody_of(rbody), sliding_gains_of(packed)
    tau = np.empty((obs.shape[0], 3))
    for n in range(obs.shape[0]):
        o = obs[n]
        s, v, a = sliding_variables(o, p.lam)
        cols = regressor((o[0], o[1], o[2]), (o[3], o[4], o[5]), v, a, geo, rb)
        for i in range(3):
            bound = 0.0
            for j in range(THETA_SIZE - 1):
                bound += abs(cols[j][i]) * p.theta[j]
            k = p.eta + p.beta * bound + p.payload * abs(cols[THETA_SIZE - 1][i])
            K[n, i] = k
            tau[n, i] = ((M[n, i, 0] * a[0] + M[n, i, 1] * a[1] + M[n, i, 2] * a[2])
                         + (C[n, i, 0] * v[0] + C[n, i, 1] * v[1] + C[n, i, 2] * v[2]) + G[n, i]
                         + k * _sat(s[i] / p.phi[i]))
    return tau


class SlidingModeController(Controller):
    """Sliding-mode CTC with a boundary layer on the env's noisy nominal model (module docstring).

    Args:
        lam: ``Lambda``, the sliding surface's bandwidth per joint, 1/s, > 0 (default 40).
        phi: boundary-layer thickness per joint, m/s, > 0 (default 0.005: the layer's slope
            ``K / phi`` stays below ``M / dt``, the largest gain a 1 ms loop can take).
        eta: reaching margin, N, >= 0 (default 1).
        beta_bound: relative bound on the plant's masses and inertias, in [0, 1) (default 0.2,
            the largest beta of the ``mismatch`` sweep).
        payload_bound: largest unknown payload at the tool tip, kg, >= 0 (default 2).
    """

    name = "smc"
    uses_model = True

    def __init__(self, lam=40.0, phi=0.005, eta: float = 1.0, beta_bound: float = 0.2, payload_bound: float = 2.0):
        self.lam = vector("lam", lam, 3, 0.0, low_open=True)
        self.phi = vector("phi", phi, 3, 0.0, low_open=True)
        self.eta = number("eta", eta, 0.0)
        self.beta_bound = number("beta_bound", beta_bound, 0.0, 1.0, high_open=True)
        self.payload_bound = number("payload_bound", payload_bound, 0.0)
        self._robot = PSP3Robot()
        self._packed = np.concatenate([self.lam, self.phi, [self.eta, self.beta_bound, self.payload_bound],
                                       self._robot.theta])
        self.switching_gain: np.ndarray | None = None
        """The gains ``K`` (N) of the last step, (3,) or (N, 3)."""

    def _act(self, observation, model):
        single = observation.ndim == 1
        obs = observation[None] if single else observation
        M, C, G = ((model[k][None] for k in "MCG") if single else (model["M"], model["C"], model["G"]))
        K = np.empty((len(obs), 3))
        tau = _smc_law(obs, M, C, G, self._robot.geometry, self._robot.rbody, self._packed, K)
        self.switching_gain = K[0] if single else K
        return tau[0] if single else tau

    def config(self) -> dict:
        return {"name": self.name, "lam": self.lam.tolist(), "phi": self.phi.tolist(), "eta": self.eta,
                "beta_bound": self.beta_bound, "payload_bound": self.payload_bound}
