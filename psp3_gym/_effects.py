"""Compiled pieces of the realism effects (:class:`psp3_gym.realism.Realism`) inside the task step.

Layouts (per copy ``k``):

- ``effects`` (16,): ``[friction on, sensor_noise (m), velocity_noise (m/s), quantisation (m),
  filter gain (dt / (T_f + dt), < 0 when dq is measured directly), observation_delay (steps),
  lag factor exp(-dt / T_a) (0: no lag), action_delay (steps), force_noise, tip kind
  (0 none, 1 step, 2 impulse, 3 white noise, 4 periodic), magnitude (3, N), start (s), end (s),
  angular frequency (rad/s)]`` (:meth:`psp3_gym.realism.Realism.pack`);
- carried state :class:`EffectState`: ``applied`` (N, 3) the force the actuators apply (N);
  ``commands`` (N, action_delay + 1, 3) and ``measured`` (N, observation_delay + 1, 6) ring
  buffers indexed by the step modulo their length; ``sensor`` (N, 6) the last measured ``q`` (m)
  and the filtered velocity estimate (m/s); ``phase`` (N, 3) the periodic force's phases (rad);
  ``external`` (N, 3) the joint forces of this period's tip force (N);
- ``streams`` (N, 4, 2): per copy the ``(next_double, state)`` addresses of its generators:
  0 the env's ``np_random`` (reset draws, Eq. 17), 1 sensors, 2 actuators, 3 disturbance
  (:data:`STREAM_SENSOR`, ...). A stream that no effect uses is never drawn from.

Gaussian draws use the Box-Muller transform of two ``next_double`` values per pair.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from psp3_gym._kernels import JIT
from psp3_gym._rng import next_double

EFFECTS_SIZE = 16
"""Length of the packed ``effects`` array."""

STREAM_MODEL, STREAM_SENSOR, STREAM_ACTUATOR, STREAM_DISTURBANCE = 0, 1, 2, 3
"""Indices of each copy's random streams in ``streams`` (N, 4, 2)."""

TIP_NONE, TIP_STEP, TIP_IMPULSE, TIP_WHITE, TIP_PERIODIC = 0, 1, 2, 3, 4


class Effects(NamedTuple):
    """A packed ``effects`` array decoded (units in the module docstring)."""

    friction: bool
    sensing: bool
    actuators: bool
    sensor_noise: float
    velocity_noise: float
    quantisation: float
    filter_gain: float
    observation_delay: int
    lag: float
    action_delay: int
    force_noise: float
    tip_kind: int
    tip_magnitude: tuple
    tip_start: float
    tip_end: float
    tip_omega: float


class EffectState(NamedTuple):
    """What the effects carry from step to step (layouts in the module docstring)."""

    applied: np.ndarray
    commands: np.ndarray
    measured: np.ndarray
    sensor: np.ndarray
    phase: np.ndarray
    external: np.ndarray


def effect_state(num_envs: int, observation_delay: int, action_delay: int) -> EffectState:
    """Zeroed carried state of ``num_envs`` copies for those delays (steps)."""
    return EffectState(np.zeros((num_envs, 3)), np.zeros((num_envs, action_delay + 1, 3)),
                       np.zeros((num_envs, observation_delay + 1, 6)), np.zeros((num_envs, 6)), np.zeros((num_envs, 3)),
                       np.zeros((num_envs, 3)))


@njit(**JIT)
def effects_of(e):
    """A packed ``effects`` array as :class:`Effects`."""
    sensing = e[1] > 0.0 or e[2] > 0.0 or e[3] > 0.0 or e[4] >= 0.0 or e[5] > 0.0
    actuators = e[6] > 0.0 or e[7] > 0.0 or e[8] > 0.0
    return Effects(e[0] != 0.0, sensing, actuators, e[1], e[2], e[3], e[4], int(e[5]), e[6], int(e[7]), e[8], int(e[9]),
                   (e[10], e[11], e[12]), e[13], e[14], e[15])


@njit(**JIT)
def _normal_pair(stream):
    """Two independent standard normal draws from ``stream`` (its 2 addresses), by Box-Muller."""
    u1 = next_double(stream[0], stream[1])
    u2 = next_double(stream[0], stream[1])
    r = np.sqrt(-2.0 * np.log(1.0 - u1))  # 1 - u1 in (0, 1]
    return r * np.cos(2.0 * np.pi * u2), r * np.sin(2.0 * np.pi * u2)


@njit(**JIT)
def _normal3(stream):
    a, b = _normal_pair(stream)
    c, _ = _normal_pair(stream)
    return (a, b, c)


@njit(**JIT)
def restart_effects(k, eff, state, streams):
    """Copy ``k`` starts an episode: no force applied or queued; the periodic force draws its phases."""
    for i in range(3):
        state.applied[k, i] = 0.0
    state.commands[k, :, :] = 0.0
    if eff.tip_kind == TIP_PERIODIC:
        stream = streams[k, STREAM_DISTURBANCE]
        for i in range(3):
            state.phase[k, i] = 2.0 * np.pi * next_double(stream[0], stream[1])


@njit(**JIT)
def actuate(k, command, step, eff, state, streams):
    """The force (N) the actuators of copy ``k`` apply at control step ``step`` for the clipped
    ``command`` (N): delayed by ``action_delay`` steps (zero before the first command arrives),
    lagged, with multiplicative noise; stored in ``state.applied[k]``."""
    if eff.action_delay > 0:
        size = eff.action_delay + 1
        for i in range(3):
            state.commands[k, step % size, i] = command[i]
        if step >= eff.action_delay:
            slot = (step - eff.action_delay) % size
            command = (state.commands[k, slot, 0], state.commands[k, slot, 1], state.commands[k, slot, 2])
        else:
            command = (0.0, 0.0, 0.0)
    c = eff.lag
    if c > 0.0:
        command = (c * state.applied[k, 0] + (1.0 - c) * command[0], c * state.applied[k, 1] + (1.0 - c) * command[1],
                   c * state.applied[k, 2] + (1.0 - c) * command[2])
    for i in range(3):
        state.applied[k, i] = command[i]
    if eff.force_noise > 0.0:
        n = _normal3(streams[k, STREAM_ACTUATOR])
        command = (command[0] * (1.0 + eff.force_noise * n[0]), command[1] * (1.0 + eff.force_noise * n[1]),
                   command[2] * (1.0 + eff.force_noise * n[2]))
    return command


@njit(**JIT)
def tip_force(k, t, eff, state, streams):
    """The world force (N) on copy ``k``'s tool tip over the control period starting at ``t`` (s)."""
    m = eff.tip_magnitude
    kind = eff.tip_kind
    if kind == TIP_STEP or kind == TIP_IMPULSE:
        return m if eff.tip_start <= t < eff.tip_end else (0.0, 0.0, 0.0)
    if kind == TIP_WHITE:
        n = _normal3(streams[k, STREAM_DISTURBANCE])
        return (m[0] * n[0], m[1] * n[1], m[2] * n[2])
    w, p = eff.tip_omega, state.phase[k]
    return (m[0] * np.sin(w * t + p[0]), m[1] * np.sin(w * t + p[1]), m[2] * np.sin(w * t + p[2]))


@njit(**JIT)
def measure(k, q, dq, step, restart, dt, eff, state, streams, out):
    """Write copy ``k``'s observed ``q, dq`` (m, m/s) at control step ``step`` into ``out[0:6]``:
    the true ``(q, dq)`` with Gaussian noise, ``q`` quantised, ``dq`` measured or estimated by the
    filtered finite difference of the measured ``q`` (``restart``: the estimate starts at the
    measured ``dq``), then delayed by ``observation_delay`` steps (the first measurement until then)."""
    if eff.sensor_noise > 0.0 or eff.velocity_noise > 0.0:
        stream = streams[k, STREAM_SENSOR]
        a, b = _normal_pair(stream)
        c, d = _normal_pair(stream)
        e, f = _normal_pair(stream)
        q = (q[0] + eff.sensor_noise * a, q[1] + eff.sensor_noise * b, q[2] + eff.sensor_noise * c)
        dq = (dq[0] + eff.velocity_noise * d, dq[1] + eff.velocity_noise * e, dq[2] + eff.velocity_noise * f)
    res = eff.quantisation
    if res > 0.0:
        q = (np.round(q[0] / res) * res, np.round(q[1] / res) * res, np.round(q[2] / res) * res)
    s = state.sensor[k]
    if eff.filter_gain >= 0.0:
        if restart:
            for i in range(3):
                s[3 + i] = dq[i]
        else:
            g = eff.filter_gain
            for i in range(3):
                s[3 + i] += g * ((q[i] - s[i]) / dt - s[3 + i])
        dq = (s[3], s[4], s[5])
    for i in range(3):
        s[i] = q[i]
    size = eff.observation_delay + 1
    slot = step % size
    buf = state.measured[k]
    for i in range(3):
        buf[slot, i], buf[slot, 3 + i] = q[i], dq[i]
    seen = buf[(step - eff.observation_delay) % size] if step >= eff.observation_delay else buf[0]
    for i in range(6):
        out[i] = seen[i]
