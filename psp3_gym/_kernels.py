"""Compiled single-sample kernels of the 3-PSP model and their batch loops.

Notation follows ``DESIGN.md`` section 1. ``geom = (a, h)``; ``cth, sth`` are the
cosines and sines of the column angles; ``inertia`` is the 3x3 rotating inertia in
the star frame; ``masses = (m_leg, m_star, g)``.

The closure equations ``A x = r`` (9 unknowns ``x = [v_P; w; rhod]``) are solved in
the star frame ``(x, y, n)`` without forming the 9x9 matrix ``A``: with
``e_i = c_i x + s_i y`` and ``t_i = n x e_i`` the components of leg ``i``'s equation
``v + rho_i (w x e_i) + rhod_i e_i = r_i`` along ``n``, ``t_i`` and ``e_i`` are

    v.n - rho_i w.t_i = r_i.n        -> 3x3 system K1 in (v_n, w_x, w_y)
    v.t_i + rho_i w.n = r_i.t_i      -> 3x3 system K2 in (v_x, v_y, w_n)
    rhod_i = r_i.e_i - v.e_i
"""

from __future__ import annotations

import numpy as np
from numba import njit

_SQRT3_2 = np.sqrt(3.0) / 2.0


@njit(cache=True, error_model="numpy")
def _cross(u, v):
    return np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


@njit(cache=True, error_model="numpy")
def _norm(u):
    return np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])


@njit(cache=True, error_model="numpy")
def _mv(A, x):
    """``A @ x`` for a small matrix and vector (explicit loops: faster than BLAS at 3x3)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out


@njit(cache=True, error_model="numpy")
def _mm(A, B):
    """``A @ B`` for small matrices."""
    out = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            for j in range(B.shape[1]):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True, error_model="numpy")
def _tm(A, B):
    """``A.T @ B`` for small matrices."""
    out = np.zeros((A.shape[1], B.shape[1]))
    for k in range(A.shape[0]):
        for i in range(A.shape[1]):
            a = A[k, i]
            for j in range(B.shape[1]):
                out[i, j] += a * B[k, j]
    return out


@njit(cache=True, error_model="numpy")
def _tv(A, x):
    """``A.T @ x`` for a small matrix and vector."""
    out = np.zeros(A.shape[1])
    for k in range(A.shape[0]):
        for i in range(A.shape[1]):
            out[i] += A[k, i] * x[k]
    return out


@njit(cache=True, error_model="numpy")
def _inv3(K):
    """Inverse of a 3x3 matrix by its adjugate (inf/nan when singular)."""
    inv = np.empty((3, 3))
    inv[0, 0] = K[1, 1] * K[2, 2] - K[1, 2] * K[2, 1]
    inv[0, 1] = K[0, 2] * K[2, 1] - K[0, 1] * K[2, 2]
    inv[0, 2] = K[0, 1] * K[1, 2] - K[0, 2] * K[1, 1]
    inv[1, 0] = K[1, 2] * K[2, 0] - K[1, 0] * K[2, 2]
    inv[1, 1] = K[0, 0] * K[2, 2] - K[0, 2] * K[2, 0]
    inv[1, 2] = K[0, 2] * K[1, 0] - K[0, 0] * K[1, 2]
    inv[2, 0] = K[1, 0] * K[2, 1] - K[1, 1] * K[2, 0]
    inv[2, 1] = K[0, 1] * K[2, 0] - K[0, 0] * K[2, 1]
    inv[2, 2] = K[0, 0] * K[1, 1] - K[0, 1] * K[1, 0]
    det = K[0, 0] * inv[0, 0] + K[0, 1] * inv[1, 0] + K[0, 2] * inv[2, 0]
    return inv / det


@njit(cache=True, error_model="numpy")
def joint_centres(q, a, cth, sth):
    """Spherical-joint centres ``S_i`` (3x3, row i), m."""
    S = np.empty((3, 3))
    for i in range(3):
        S[i, 0] = a * cth[i]
        S[i, 1] = a * sth[i]
        S[i, 2] = q[i]
    return S


@njit(cache=True, error_model="numpy")
def pose(q, a, cth, sth):
    """Closed-form forward kinematics: star centre ``P``, orientation ``R``, slides ``rho``."""
    S = joint_centres(q, a, cth, sth)
    P = np.zeros(3)
    total = 0.0
    for i in range(3):
        j = (i + 1) % 3
        k = (i + 2) % 3
        u = S[j] - S[i]
        v = S[k] - S[i]
        lu_lv = _norm(u) * _norm(v)
        cos_a = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / lu_lv
        sin_a = _norm(_cross(u, v)) / lu_lv
        weight = _norm(S[k] - S[j]) / (0.5 * sin_a + _SQRT3_2 * cos_a)
        P += weight * S[i]
        total += weight
    P /= total
    n = _cross(S[1] - S[0], S[2] - S[0])
    n /= _norm(n)
    x = S[0] - P
    x /= _norm(x)
    y = _cross(n, x)
    R = np.empty((3, 3))
    R[:, 0] = x
    R[:, 1] = y
    R[:, 2] = n
    rho = np.empty(3)
    for i in range(3):
        rho[i] = _norm(S[i] - P)
    return P, R, rho


@njit(cache=True, error_model="numpy")
def _closure_inverses(rho, cth, sth):
    K1 = np.empty((3, 3))
    K2 = np.empty((3, 3))
    for i in range(3):
        K1[i, 0] = 1.0
        K1[i, 1] = rho[i] * sth[i]
        K1[i, 2] = -rho[i] * cth[i]
        K2[i, 0] = -sth[i]
        K2[i, 1] = cth[i]
        K2[i, 2] = rho[i]
    return _inv3(K1), _inv3(K2)


@njit(cache=True, error_model="numpy")
def _solve_closure(r, R, K1inv, K2inv, cth, sth):
    """Solve ``A x = r`` for ``m`` right-hand sides ``r`` (3 legs, 3, m).

    Returns ``v`` (3, m), ``w`` (3, m) and ``rhod`` (3, m) in the world frame.
    """
    m = r.shape[2]
    x = R[:, 0]
    y = R[:, 1]
    n = R[:, 2]
    v = np.empty((3, m))
    w = np.empty((3, m))
    rhod = np.empty((3, m))
    rn = np.empty(3)
    rt = np.empty(3)
    e = np.empty((3, 3))
    for i in range(3):
        e[i] = cth[i] * x + sth[i] * y
    for c in range(m):
        for i in range(3):
            t = -sth[i] * x + cth[i] * y
            rn[i] = r[i, 0, c] * n[0] + r[i, 1, c] * n[1] + r[i, 2, c] * n[2]
            rt[i] = r[i, 0, c] * t[0] + r[i, 1, c] * t[1] + r[i, 2, c] * t[2]
        a1 = _mv(K1inv, rn)  # (v_n, w_x, w_y)
        a2 = _mv(K2inv, rt)  # (v_x, v_y, w_n)
        v[:, c] = a2[0] * x + a2[1] * y + a1[0] * n
        w[:, c] = a1[1] * x + a1[2] * y + a2[2] * n
        for i in range(3):
            rhod[i, c] = (r[i, 0, c] - v[0, c]) * e[i, 0] + (r[i, 1, c] - v[1, c]) * e[i, 1] \
                + (r[i, 2, c] - v[2, c]) * e[i, 2]
    return v, w, rhod


@njit(cache=True, error_model="numpy")
def jacobian(q, a, cth, sth):
    """Pose and velocity maps: ``P, R, rho, Jv, Jw, Jrho`` (each J 3x3, columns = joints)."""
    P, R, rho = pose(q, a, cth, sth)
    K1inv, K2inv = _closure_inverses(rho, cth, sth)
    r = np.zeros((3, 3, 3))
    for i in range(3):
        r[i, 2, i] = 1.0
    Jv, Jw, Jr = _solve_closure(r, R, K1inv, K2inv, cth, sth)
    return P, R, rho, Jv, Jw, Jr, K1inv, K2inv


@njit(cache=True, error_model="numpy")
def _leg_directions(R, cth, sth):
    e = np.empty((3, 3))
    for i in range(3):
        e[i] = cth[i] * R[:, 0] + sth[i] * R[:, 1]
    return e


@njit(cache=True, error_model="numpy")
def jacobian_rate(q, dq, a, cth, sth):
    """``Jv, Jw, Jrho`` and their time derivatives ``Jdv, Jdw, Jdrho`` (DESIGN: Jd = -A^-1 Ad J)."""
    P, R, rho, Jv, Jw, Jr, K1inv, K2inv = jacobian(q, a, cth, sth)
    omega = _mv(Jw, dq)
    rhod = _mv(Jr, dq)
    e = _leg_directions(R, cth, sth)
    r = np.empty((3, 3, 3))
    for i in range(3):
        we = _cross(omega, e[i])
        for j in range(3):
            wj = Jw[:, j]
            r[i, :, j] = rhod[i] * _cross(e[i], wj) + rho[i] * _cross(we, wj) - we * Jr[i, j]
    Jdv, Jdw, Jdr = _solve_closure(r, R, K1inv, K2inv, cth, sth)
    return P, R, rho, Jv, Jw, Jr, Jdv, Jdw, Jdr


@njit(cache=True, error_model="numpy")
def _skew(u):
    S = np.zeros((3, 3))
    S[0, 1] = -u[2]
    S[0, 2] = u[1]
    S[1, 0] = u[2]
    S[1, 2] = -u[0]
    S[2, 0] = -u[1]
    S[2, 1] = u[0]
    return S


@njit(cache=True, error_model="numpy")
def model(q, dq, a, cth, sth, inertia, masses):
    """Dynamic model ``M`` (3x3, kg), ``C`` (3x3, kg/s), ``G`` (3, N)."""
    m_leg, m_star, g = masses[0], masses[1], masses[2]
    P, R, rho, Jv, Jw, Jr, Jdv, Jdw, Jdr = jacobian_rate(q, dq, a, cth, sth)
    Iw = _mm(_mm(R, inertia), R.T)
    omega = _mv(Jw, dq)
    IwJw = _mm(Iw, Jw)
    M = m_star * _tm(Jv, Jv) + _tm(Jw, IwJw)
    for i in range(3):
        M[i, i] += m_leg
    C = m_star * _tm(Jv, Jdv) + _tm(Jw, _mm(Iw, Jdw) + _mm(_skew(omega), IwJw))
    G = np.empty(3)
    for i in range(3):
        G[i] = g * (m_leg + m_star * Jv[2, i])
    return M, C, G


@njit(cache=True, error_model="numpy")
def bias_force(q, dq, a, cth, sth, inertia, masses):
    """``M`` and ``C(q, dq) dq + G(q)`` from the acceleration analysis (one bias solve)."""
    m_leg, m_star, g = masses[0], masses[1], masses[2]
    P, R, rho, Jv, Jw, Jr, K1inv, K2inv = jacobian(q, a, cth, sth)
    omega = _mv(Jw, dq)
    rhod = _mv(Jr, dq)
    e = _leg_directions(R, cth, sth)
    r = np.empty((3, 3, 1))
    for i in range(3):
        we = _cross(omega, e[i])
        r[i, :, 0] = -(2.0 * rhod[i] * we + rho[i] * _cross(omega, we))
    acc_v, acc_w, acc_r = _solve_closure(r, R, K1inv, K2inv, cth, sth)
    Iw = _mm(_mm(R, inertia), R.T)
    M = m_star * _tm(Jv, Jv) + _tm(Jw, _mm(Iw, Jw))
    for i in range(3):
        M[i, i] += m_leg
    Iw_omega = _mv(Iw, omega)
    h = m_star * _tv(Jv, acc_v[:, 0]) + _tv(Jw, _mv(Iw, acc_w[:, 0]) + _cross(omega, Iw_omega))
    for i in range(3):
        h[i] += g * (m_leg + m_star * Jv[2, i])
    return M, h


@njit(cache=True, error_model="numpy")
def _solve3(M, b):
    return _mv(_inv3(M), b)


@njit(cache=True, error_model="numpy")
def acceleration(q, dq, tau, a, cth, sth, inertia, masses):
    """Forward dynamics ``ddq = M^-1 (tau - C dq - G)``, m/s^2."""
    M, h = bias_force(q, dq, a, cth, sth, inertia, masses)
    return _solve3(M, tau - h)


@njit(cache=True, error_model="numpy")
def rk4(q, dq, tau, ddq0, dt, a, cth, sth, inertia, masses):
    """One classical Runge-Kutta step of length ``dt`` with zero-order-hold ``tau``.

    ``ddq0`` is the acceleration at the start of the step (often already known).
    """
    k1q, k1v = dq, ddq0
    q2, v2 = q + 0.5 * dt * k1q, dq + 0.5 * dt * k1v
    k2q, k2v = v2, acceleration(q2, v2, tau, a, cth, sth, inertia, masses)
    q3, v3 = q + 0.5 * dt * k2q, dq + 0.5 * dt * k2v
    k3q, k3v = v3, acceleration(q3, v3, tau, a, cth, sth, inertia, masses)
    q4, v4 = q + dt * k3q, dq + dt * k3v
    k4q, k4v = v4, acceleration(q4, v4, tau, a, cth, sth, inertia, masses)
    q_new = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
    dq_new = dq + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q_new, dq_new


@njit(cache=True, error_model="numpy")
def interior_cosines(q, a, cth, sth):
    """Cosines of the interior angles of the triangle of S-joints (angle 120 deg is singular)."""
    S = joint_centres(q, a, cth, sth)
    cos = np.empty(3)
    for i in range(3):
        u = S[(i + 1) % 3] - S[i]
        v = S[(i + 2) % 3] - S[i]
        cos[i] = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (_norm(u) * _norm(v))
    return cos


@njit(cache=True, error_model="numpy")
def workspace_ok(q, a, cth, sth, limits):
    """``limits = (q_low, q_high, rho_max, cos_min)``: strokes, arm length and the smallest
    allowed cosine of an interior angle. False for any non-finite ``q``."""
    for i in range(3):
        if not (limits[0] <= q[i] <= limits[1]):
            return False
    cos = interior_cosines(q, a, cth, sth)
    for i in range(3):
        if not (cos[i] >= limits[3]):
            return False
    _, _, rho = pose(q, a, cth, sth)
    for i in range(3):
        if not (rho[i] <= limits[2]):
            return False
    return True


# ----------------------------------------------------------------------------- batches

@njit(cache=True, error_model="numpy")
def batch_pose(Q, a, cth, sth):
    n = Q.shape[0]
    P = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    rho = np.empty((n, 3))
    for k in range(n):
        P[k], R[k], rho[k] = pose(Q[k], a, cth, sth)
    return P, R, rho


@njit(cache=True, error_model="numpy")
def batch_interior_cosines(Q, a, cth, sth):
    cos = np.empty((Q.shape[0], 3))
    for k in range(Q.shape[0]):
        cos[k] = interior_cosines(Q[k], a, cth, sth)
    return cos


@njit(cache=True, error_model="numpy")
def batch_workspace_ok(Q, a, cth, sth, limits):
    ok = np.empty(Q.shape[0], dtype=np.bool_)
    for k in range(Q.shape[0]):
        ok[k] = workspace_ok(Q[k], a, cth, sth, limits)
    return ok


@njit(cache=True, error_model="numpy")
def batch_jacobian(Q, a, cth, sth):
    n = Q.shape[0]
    J = np.empty((n, 9, 3))
    for k in range(n):
        _, _, _, Jv, Jw, Jr, _, _ = jacobian(Q[k], a, cth, sth)
        J[k, 0:3] = Jv
        J[k, 3:6] = Jw
        J[k, 6:9] = Jr
    return J


@njit(cache=True, error_model="numpy")
def batch_jacobian_rate(Q, DQ, a, cth, sth):
    n = Q.shape[0]
    Jd = np.empty((n, 9, 3))
    for k in range(n):
        _, _, _, _, _, _, Jdv, Jdw, Jdr = jacobian_rate(Q[k], DQ[k], a, cth, sth)
        Jd[k, 0:3] = Jdv
        Jd[k, 3:6] = Jdw
        Jd[k, 6:9] = Jdr
    return Jd


@njit(cache=True, error_model="numpy")
def batch_model(Q, DQ, a, cth, sth, inertia, masses):
    n = Q.shape[0]
    M = np.empty((n, 3, 3))
    C = np.empty((n, 3, 3))
    G = np.empty((n, 3))
    for k in range(n):
        M[k], C[k], G[k] = model(Q[k], DQ[k], a, cth, sth, inertia, masses)
    return M, C, G


@njit(cache=True, error_model="numpy")
def batch_bias_force(Q, DQ, a, cth, sth, inertia, masses):
    n = Q.shape[0]
    M = np.empty((n, 3, 3))
    h = np.empty((n, 3))
    for k in range(n):
        M[k], h[k] = bias_force(Q[k], DQ[k], a, cth, sth, inertia, masses)
    return M, h


@njit(cache=True, error_model="numpy")
def batch_step(Q, DQ, TAU, M0, C0, G0, dt, substeps, a, h, cth, sth, inertia, masses, limits):
    """Advance every sample by ``substeps`` RK4 steps of ``dt / substeps``.

    ``M0, C0, G0`` are the exact model at the start (reused for the first stage).
    Returns the new state, the exact model and the tool tip there, and whether the new
    state is finite and inside the workspace (``limits`` as in :func:`workspace_ok`).
    """
    n = Q.shape[0]
    Qn = np.empty((n, 3))
    DQn = np.empty((n, 3))
    M = np.empty((n, 3, 3))
    C = np.empty((n, 3, 3))
    G = np.empty((n, 3))
    tip = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    step = dt / substeps
    for k in range(n):
        q = Q[k].copy()
        dq = DQ[k].copy()
        ddq0 = _solve3(M0[k], TAU[k] - _mv(C0[k], dq) - G0[k])
        for s in range(substeps):
            if s > 0:
                ddq0 = acceleration(q, dq, TAU[k], a, cth, sth, inertia, masses)
            q, dq = rk4(q, dq, TAU[k], ddq0, step, a, cth, sth, inertia, masses)
        Qn[k] = q
        DQn[k] = dq
        M[k], C[k], G[k] = model(q, dq, a, cth, sth, inertia, masses)
        P, R, _ = pose(q, a, cth, sth)
        tip[k] = P - h * R[:, 2]
        ok[k] = workspace_ok(q, a, cth, sth, limits) and np.all(np.isfinite(dq)) \
            and np.all(np.isfinite(M[k])) and np.all(np.isfinite(C[k])) and np.all(np.isfinite(G[k]))
    return Qn, DQn, M, C, G, tip, ok
