"""The compiled step of the tracking task: one call advances (or restarts) every copy and
writes its observation, reward terms, episode end and the noisy nominal model.

The step takes its inputs grouped in a few structures, built once by
:class:`psp3_gym.simulation.BatchSimulation` and passed as plain tuples (numba dispatches
those faster than named tuples); the kernel names them on entry. Per copy ``k``:

- :class:`Plant`: ``geometry``, ``bodies`` (N, 7), ``limits`` (layouts of
  :mod:`psp3_gym._kernels`) and ``friction`` (N or 1, 11) (:data:`psp3_gym._kernels.FRICTION_SIZE`);
- :class:`Nominal`: the controllers' model, ``geometry``, ``body`` (1, 7), and ``differs``
  (1,) bool: whether some plant differs from it (else the plant's own model is reused);
- :class:`Task`: ``settings`` (5,) ``[dt (s), force limit (N), force-penalty weight, Eq. 17
  alpha, RK4 substeps]``; ``paths`` (R, T_max + 1, 12): per path and control step the
  reference tip (m), ``q_ref`` (m), ``dq_ref`` (m/s) and ``ddq_ref`` (m/s^2); copy ``k``
  follows ``paths[path_index[k]]`` for ``path_steps[k]`` steps;
- :class:`Carried`: ``state`` (N, 6) the true ``q`` (m), ``dq`` (m/s); ``plant_model``
  (N, 21) the plant's exact ``M, C, G`` at ``state`` (:data:`MODEL_SIZE`), reused as the
  first RK4 stage of the next step; ``tip`` (N, 3) the plant's tool tip (m);
  ``step_index`` (N,); ``starts`` (N, 6) the state a restarting copy is put on;
- ``effects`` and :class:`psp3_gym._effects.EffectState`, ``streams`` (N, 4, 2): the
  realism effects and every copy's random streams (:mod:`psp3_gym._effects`). With
  ``alpha > 0`` every copy that observes draws ``u`` in [0, 1) per model element from stream
  0, in order, and the controllers' model is ``m (1 + alpha (2 u - 1))`` (Eq. 17): the draws
  and values of :func:`psp3_gym.noise.perturb_model` with that generator;
- :class:`Outputs`: ``obs`` (N, 15) (layout of :data:`psp3_gym.simulation.OBS_SIZE`),
  ``model`` (N, 21) the noisy nominal model at the observed state, ``tau`` (N, 3) the applied
  actuator forces (N), ``rewards`` (N, 3) ``[reward, reward_tip, reward_force]``,
  ``tip_error`` (N,) (m) and ``ended`` (N, 2) ``[terminated, truncated]``. Only the rows of
  copies that moved or restarted are written.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from psp3_gym._effects import (
    STREAM_MODEL,
    TIP_NONE,
    EffectState,
    actuate,
    effects_of,
    measure,
    restart_effects,
    tip_force,
)
from psp3_gym._kernels import (
    JIT,
    add,
    body_of,
    finite,
    friction_of,
    geometry_of,
    limits_of,
    model,
    step_state,
    tip_force_map,
    tool_tip,
    vec,
)
from psp3_gym._rng import next_double

MODEL_SIZE = 21
"""Elements of ``M`` (9, row-major), ``C`` (9, row-major) and ``G`` (3), in that order."""


class Plant(NamedTuple):
    """What is integrated (layouts in the module docstring)."""

    geometry: np.ndarray
    bodies: np.ndarray
    limits: np.ndarray
    friction: np.ndarray


class Nominal(NamedTuple):
    """The model the controllers are told."""

    geometry: np.ndarray
    body: np.ndarray
    differs: np.ndarray


class Task(NamedTuple):
    """Task settings and the reference paths of the copies."""

    settings: np.ndarray
    paths: np.ndarray
    path_index: np.ndarray
    path_steps: np.ndarray


class Carried(NamedTuple):
    """The true state carried from step to step."""

    state: np.ndarray
    plant_model: np.ndarray
    tip: np.ndarray
    step_index: np.ndarray
    starts: np.ndarray


class Outputs(NamedTuple):
    """What every step writes for the copies that moved or restarted."""

    obs: np.ndarray
    model: np.ndarray
    tau: np.ndarray
    rewards: np.ndarray
    tip_error: np.ndarray
    ended: np.ndarray


class Settings(NamedTuple):
    dt: float
    force_limit: float
    force_penalty: float
    alpha: float
    substeps: int


@njit(**JIT)
def _store_model(out, M, C, G):
    for i in range(3):
        for j in range(3):
            out[3 * i + j] = M[i][j]
            out[9 + 3 * i + j] = C[i][j]
        out[18 + i] = G[i]


@njit(**JIT)
def _model_rows(m):
    """``M, C, G`` as tuples from a packed row of 21."""
    M = ((m[0], m[1], m[2]), (m[3], m[4], m[5]), (m[6], m[7], m[8]))
    C = ((m[9], m[10], m[11]), (m[12], m[13], m[14]), (m[15], m[16], m[17]))
    return M, C, (m[18], m[19], m[20])


@njit(**JIT)
def _restart(k, c, geo, body):
    q, dq = vec(c.starts[k, 0:3]), vec(c.starts[k, 3:6])
    M, C, G, P, R, _, _ = model(q, dq, geo, body)
    _store_model(c.plant_model[k], M, C, G)
    t = tool_tip(P, R, geo)
    for i in range(3):
        c.state[k, i], c.state[k, 3 + i], c.tip[k, i] = q[i], dq[i], t[i]
    c.step_index[k] = 0


@njit(**JIT)
def _clip(a, limit):
    """A commanded force: non-finite becomes 0, then clipped to +-limit (N)."""
    return min(max(a if np.isfinite(a) else 0.0, -limit), limit)


@njit(**JIT)
def _move(k, tau, c, geo, body, fr, lim, st):
    """Integrate copy ``k`` over one control period under the joint forces ``tau`` (N); returns whether
    the new state is in the workspace."""
    q, dq = vec(c.state[k, 0:3]), vec(c.state[k, 3:6])
    M0, C0, G0 = _model_rows(c.plant_model[k])
    q, dq, M, C, G, P, R, ok = step_state(q, dq, tau, M0, C0, G0, st.dt, st.substeps, geo, body, lim, fr)
    if finite(q) and finite(dq) and finite(M[0]) and finite(M[1]) and finite(M[2]) and finite(C[0]) \
            and finite(C[1]) and finite(C[2]):  # a non-finite state is not taken: the last finite one stays
        _store_model(c.plant_model[k], M, C, G)
        t = tool_tip(P, R, geo)
        for i in range(3):
            c.state[k, i], c.state[k, 3 + i], c.tip[k, i] = q[i], dq[i], t[i]
    c.step_index[k] += 1
    return ok


@njit(**JIT)
def _actuators_and_disturbance(actions, active, restart, c, geo, st, eff, eff_state, streams, out):
    """A pass of its own over the moving copies (the plain loop stays lean): the force each
    copy's actuators apply for its clipped command (into ``out.tau``) and the joint forces of
    the tip force at its state (into ``eff_state.external``)."""
    limit = st.force_limit
    for k in range(c.state.shape[0]):
        if restart[k] or not active[k]:
            continue
        step = c.step_index[k]
        a = actions[k]
        tau = (_clip(a[0], limit), _clip(a[1], limit), _clip(a[2], limit))
        if eff.actuators:
            tau = actuate(k, tau, step, eff, eff_state, streams)
        for i in range(3):
            out.tau[k, i] = tau[i]
        if eff.tip_kind != TIP_NONE:
            f = tip_force_map(vec(c.state[k, 0:3]), tip_force(k, step * st.dt, eff, eff_state, streams), geo)
            for i in range(3):
                eff_state.external[k, i] = f[i]


def entry_point(kernel, *example):
    """The machine code of the numba ``kernel`` for the types of the ``example`` arguments.

    A call of it skips numba's type dispatch, which on every call types each argument: for
    :func:`advance`'s nested tuples of about 30 arrays, 1.5 us of the 6 us a single-env step
    costs. Call it only with arguments of exactly these types (dtype, dimensions, layout).
    """
    return kernel.compile(tuple(numba.typeof(value) for value in example))


@njit(**JIT)
def advance(actions, active, restart, plant, nominal, task, effects, carried, effect_state, streams, outputs):
    """One control period of every copy (layouts in the module docstring).

    Copies with ``restart[k]`` are put on ``starts[k]`` (q, dq) at step 0; copies with
    ``active[k]`` (and not restarting) integrate ``actions[k]`` (N; non-finite entries
    become 0, then clipped to the force limit, then through the actuator effects) over
    ``dt`` with ``substeps`` RK4 steps on their own plant (``bodies[k]``, ``friction[k]``,
    terminated outside ``limits``, truncated after ``path_steps[k]`` steps). Then each of
    them observes: its measured state and its path at its step, the tip error, the reward
    terms and the nominal model at the observed state (the plant's own model when no plant
    differs and the observation is exact) with Eq. 17 noise.
    """
    pl, nom = Plant(*plant), Nominal(*nominal)
    tk, c, out = Task(*task), Carried(*carried), Outputs(*outputs)
    eff_state = EffectState(*effect_state)
    geo, lim = geometry_of(pl.geometry), limits_of(pl.limits)
    nominal_geo, nominal = geometry_of(nom.geometry), body_of(nom.body, 0)
    s_ = tk.settings
    st = Settings(s_[0], s_[1], s_[2], s_[3], int(s_[4]))
    eff = effects_of(effects)
    differs = nom.differs[0]
    pushed = eff.actuators or eff.tip_kind != TIP_NONE
    if pushed:
        _actuators_and_disturbance(actions, active, restart, c, geo, st, eff, eff_state, streams, out)
    for k in range(c.state.shape[0]):
        body = body_of(pl.bodies, k)
        if restart[k]:
            _restart(k, c, geo, body)
            restart_effects(k, eff, eff_state, streams)
            for i in range(3):
                out.tau[k, i] = 0.0
                out.rewards[k, i] = 0.0
            out.ended[k, 0] = out.ended[k, 1] = False
        elif active[k]:
            a, limit = actions[k], st.force_limit
            command = (_clip(a[0], limit), _clip(a[1], limit), _clip(a[2], limit))
            force = 0.0
            for i in range(3):
                force += (command[i] / limit) ** 2
            if not pushed:
                tau = command
                for i in range(3):
                    out.tau[k, i] = tau[i]
            elif eff.tip_kind == TIP_NONE:
                tau = vec(out.tau[k])
            else:
                tau = add(vec(out.tau[k]), vec(eff_state.external[k]))
            ok = _move(k, tau, c, geo, body, friction_of(pl.friction, k, eff.friction), lim, st)
            out.ended[k, 0] = not ok
            out.ended[k, 1] = ok and c.step_index[k] >= tk.path_steps[k]
        else:
            continue
        s = c.step_index[k]
        ref = tk.paths[tk.path_index[k], s]
        e0, e1, e2 = c.tip[k, 0] - ref[0], c.tip[k, 1] - ref[1], c.tip[k, 2] - ref[2]
        out.tip_error[k] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if not restart[k]:
            out.rewards[k, 1] = -out.tip_error[k] / 1e-3
            out.rewards[k, 2] = -st.force_penalty * force
            out.rewards[k, 0] = out.rewards[k, 1] + out.rewards[k, 2]
        if not eff.sensing:
            _observe(k, c.state[k], ref, differs, nominal_geo, nominal, st.alpha, c, streams, out)
    if eff.sensing:  # a pass of its own: the plain loop above stays as lean as without effects
        for k in range(c.state.shape[0]):
            if restart[k] or active[k]:
                s = c.step_index[k]
                measure(k, vec(c.state[k, 0:3]), vec(c.state[k, 3:6]), s, restart[k], st.dt, eff, eff_state, streams,
                        out.obs[k])
                _observe(k, out.obs[k], tk.paths[tk.path_index[k], s], True, nominal_geo, nominal, st.alpha, c,
                         streams, out)


@njit(**JIT)
def _observe(k, measured, ref, differs, nominal_geo, nominal, alpha, c, streams, out):
    """Copy ``k`` observes the state ``measured`` (q, dq) and the reference row ``ref``; its controllers'
    model is the nominal one at ``measured`` (the plant's own when no plant ``differs``) with Eq. 17 noise."""
    obs = out.obs[k]
    for i in range(6):
        obs[i] = measured[i]
    for i in range(9):
        obs[6 + i] = ref[3 + i]
    if differs:
        M, C, G, _, _, _, _ = model(vec(obs[0:3]), vec(obs[3:6]), nominal_geo, nominal)
        _store_model(out.model[k], M, C, G)
    else:
        out.model[k, :] = c.plant_model[k, :]
    if alpha != 0.0:
        function, rng_state = streams[k, STREAM_MODEL, 0], streams[k, STREAM_MODEL, 1]
        for j in range(21):
            u = next_double(function, rng_state)
            out.model[k, j] = out.model[k, j] * (1.0 + alpha * (2.0 * u - 1.0))
