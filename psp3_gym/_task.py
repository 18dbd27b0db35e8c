"""The compiled step of the tracking task: one call advances (or restarts) every copy and
writes its observation, reward terms, episode end and the noisy nominal model.

Layouts (per copy ``k``; see :mod:`psp3_gym._kernels` for ``geometry``, ``bodies`` and ``limits``):

- ``state`` (N, 6): ``q`` (m), ``dq`` (m/s) of the plant;
- ``plant_model`` (N, 21): the plant's exact ``M`` (row-major, kg), ``C`` (row-major,
  kg/s) and ``G`` (N) at ``state``, reused as the first RK4 stage of the next step;
- ``tip`` (N, 3): the plant's tool tip, m; ``step_index`` (N,): control steps taken;
- ``reference`` (T + 1, 12): per control step the reference tip (m), ``q_ref`` (m),
  ``dq_ref`` (m/s) and ``ddq_ref`` (m/s^2);
- ``task`` (4,): control period ``dt`` (s), force limit (N), force-penalty weight and
  the Eq. 17 noise level ``alpha``;
- ``generators`` (N, 2): the ``(next_double, state)`` addresses of each copy's NumPy
  generator (:class:`psp3_gym._rng.Generators`). With ``alpha > 0`` every copy that
  observes draws ``u`` in [0, 1) per model element, in order, and the controllers' model
  is ``m (1 + alpha (2 u - 1))`` (Eq. 17): the draws and values of
  :func:`psp3_gym.noise.perturb_model` with that generator.

Outputs: ``obs`` (N, 15) (layout of :data:`psp3_gym.simulation.OBS_SIZE`), ``model``
(N, 21) the noisy nominal model at the observed state, ``tau`` (N, 3) the applied forces
(N), ``rewards`` (N, 3) ``[reward, reward_tip, reward_force]``, ``tip_error`` (N,) (m)
and ``ended`` (N, 2) ``[terminated, truncated]``. Only the rows of copies that moved or
restarted are written.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from psp3_gym._kernels import (
    JIT,
    body_of,
    finite,
    geometry_of,
    in_workspace,
    integrate,
    limits_of,
    model,
    mv,
    solve3,
    sub,
    tool_tip,
    vec,
)
from psp3_gym._rng import next_double

MODEL_SIZE = 21
"""Elements of ``M`` (9, row-major), ``C`` (9, row-major) and ``G`` (3), in that order."""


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
def _restart(k, start, state, plant_model, tip, step_index, geo, body):
    q, dq = vec(start[0:3]), vec(start[3:6])
    M, C, G, P, R, _, _ = model(q, dq, geo, body)
    _store_model(plant_model[k], M, C, G)
    t = tool_tip(P, R, geo)
    for i in range(3):
        state[k, i], state[k, 3 + i], tip[k, i] = q[i], dq[i], t[i]
    step_index[k] = 0


@njit(**JIT)
def _move(k, action, state, plant_model, tip, step_index, geo, body, lim, dt, substeps, force_limit, tau_out):
    """Integrate copy ``k`` over one control period; returns whether the new state is in the workspace."""
    for i in range(3):
        a = action[i] if np.isfinite(action[i]) else 0.0
        tau_out[i] = min(max(a, -force_limit), force_limit)
    tau = vec(tau_out)
    q, dq = vec(state[k, 0:3]), vec(state[k, 3:6])
    M0, C0, G0 = _model_rows(plant_model[k])
    ddq0 = solve3(M0, sub(sub(tau, mv(C0, dq)), G0))
    q, dq = integrate(q, dq, tau, ddq0, dt, substeps, geo, body)
    M, C, G, P, R, rho, cosines = model(q, dq, geo, body)
    ok = (in_workspace(q, rho, cosines, lim) and finite(dq) and finite(M[0]) and finite(M[1]) and finite(M[2])
          and finite(C[0]) and finite(C[1]) and finite(C[2]) and finite(G))
    if finite(q) and finite(dq) and finite(M[0]) and finite(M[1]) and finite(M[2]) and finite(C[0]) \
            and finite(C[1]) and finite(C[2]):  # a non-finite state is not taken: the last finite one stays
        _store_model(plant_model[k], M, C, G)
        t = tool_tip(P, R, geo)
        for i in range(3):
            state[k, i], state[k, 3 + i], tip[k, i] = q[i], dq[i], t[i]
    step_index[k] += 1
    return ok


@njit(**JIT)
def advance(state, plant_model, tip, step_index, actions, active, restart, starts,
            plant_geometry, bodies, limits, nominal_geometry, nominal_body, mismatch,
            reference, task, substeps, generators, obs, model_out, tau, rewards, tip_error, ended):
    """One control period of every copy (layouts in the module docstring).

    Copies with ``restart[k]`` are put on ``starts[k]`` (q, dq) at step 0; copies with
    ``active[k]`` (and not restarting) integrate ``actions[k]`` (N; non-finite entries
    become 0, then clipped to the force limit) over ``dt`` with ``substeps`` RK4 steps
    on their own plant (``bodies[k]``, ``plant_geometry``, terminated outside
    ``limits``). Then each of them observes: its state and the reference at its step,
    the tip error, the reward terms and the nominal model (``nominal_geometry``,
    ``nominal_body``; the plant's own model when ``mismatch`` is False) with Eq. 17 noise.
    """
    geo, lim = geometry_of(plant_geometry), limits_of(limits)
    nominal_geo, nominal = geometry_of(nominal_geometry), body_of(nominal_body, 0)
    dt, force_limit, force_penalty, alpha = task[0], task[1], task[2], task[3]
    max_steps = reference.shape[0] - 1
    for k in range(state.shape[0]):
        body = body_of(bodies, k)
        if restart[k]:
            _restart(k, starts[k], state, plant_model, tip, step_index, geo, body)
            for i in range(3):
                tau[k, i] = 0.0
                rewards[k, i] = 0.0
            ended[k, 0] = ended[k, 1] = False
        elif active[k]:
            ok = _move(k, actions[k], state, plant_model, tip, step_index, geo, body, lim, dt, substeps,
                       force_limit, tau[k])
            ended[k, 0] = not ok
            ended[k, 1] = ok and step_index[k] >= max_steps
        else:
            continue
        s = step_index[k]
        ref = reference[s]
        e0, e1, e2 = tip[k, 0] - ref[0], tip[k, 1] - ref[1], tip[k, 2] - ref[2]
        tip_error[k] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if not restart[k]:
            force = 0.0
            for i in range(3):
                force += (tau[k, i] / force_limit) ** 2
            rewards[k, 1] = -tip_error[k] / 1e-3
            rewards[k, 2] = -force_penalty * force
            rewards[k, 0] = rewards[k, 1] + rewards[k, 2]
        for i in range(6):
            obs[k, i] = state[k, i]
        for i in range(9):
            obs[k, 6 + i] = ref[3 + i]
        if mismatch:
            M, C, G, _, _, _, _ = model(vec(state[k, 0:3]), vec(state[k, 3:6]), nominal_geo, nominal)
            _store_model(model_out[k], M, C, G)
        else:
            model_out[k, :] = plant_model[k, :]
        if alpha != 0.0:
            function, rng_state = generators[k, 0], generators[k, 1]
            for j in range(21):
                u = next_double(function, rng_state)
                model_out[k, j] = model_out[k, j] * (1.0 + alpha * (2.0 * u - 1.0))
