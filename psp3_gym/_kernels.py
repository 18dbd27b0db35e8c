"""Compiled kernels of the 3-PSP model: single-sample tuple arithmetic and the batch loops
that :class:`~psp3_gym.robot.PSP3Robot` calls.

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

Implementation. The hot path allocates nothing: 3-vectors and 3x3 matrices are tuples of
floats (LLVM keeps them in registers), every helper returns new tuples, and only the
``batch_*`` functions allocate arrays, for their outputs. Jacobian-like matrices are stored as
tuples of columns (one per joint), others as tuples of rows. Every quantity is computed
with the same floating-point operations in the same order as the earlier array
implementation (world-frame right-hand sides and ``I_w = R I R^T``), so results are
bit-identical to it; keep that in mind before "simplifying" an expression.

Batch loops are serial: numba's threads (``prange``) halve ``batch_step`` at N >= 16 on
idle cores but made it several times slower whenever other processes kept the two cores
busy, and the serial loop already meets the vector env's throughput goal.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_SQRT3_2 = np.sqrt(3.0) / 2.0
_JIT = dict(cache=True, error_model="numpy")  # no fastmath: the NaN checks must survive


# ----------------------------------------------------------------------------- tuples

@njit(**_JIT)
def _vec(x):
    """First three entries of an array (or tuple) as a 3-tuple."""
    return (x[0], x[1], x[2])


@njit(**_JIT)
def _rows(A):
    """A 3x3 array as a tuple of row 3-tuples."""
    return ((A[0, 0], A[0, 1], A[0, 2]), (A[1, 0], A[1, 1], A[1, 2]), (A[2, 0], A[2, 1], A[2, 2]))


@njit(**_JIT)
def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


@njit(**_JIT)
def _norm(u):
    return np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])


@njit(**_JIT)
def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


@njit(**_JIT)
def _add(u, v):
    return (u[0] + v[0], u[1] + v[1], u[2] + v[2])


@njit(**_JIT)
def _sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


@njit(**_JIT)
def _axpy(u, s, v):
    """``u + s v``."""
    return (u[0] + s * v[0], u[1] + s * v[1], u[2] + s * v[2])


@njit(**_JIT)
def _mv(A, x):
    """``A x`` for a row-stored 3x3 matrix."""
    return (_dot(A[0], x), _dot(A[1], x), _dot(A[2], x))


@njit(**_JIT)
def _combine(cols, x):
    """``sum_j x_j cols_j``: a column-stored 3x3 matrix times a vector."""
    return ((cols[0][0] * x[0] + cols[1][0] * x[1]) + cols[2][0] * x[2],
            (cols[0][1] * x[0] + cols[1][1] * x[1]) + cols[2][1] * x[2],
            (cols[0][2] * x[0] + cols[1][2] * x[1]) + cols[2][2] * x[2])


@njit(**_JIT)
def _inv3(K):
    """Inverse of a row-stored 3x3 matrix by its adjugate (inf/nan when singular)."""
    i00 = K[1][1] * K[2][2] - K[1][2] * K[2][1]
    i01 = K[0][2] * K[2][1] - K[0][1] * K[2][2]
    i02 = K[0][1] * K[1][2] - K[0][2] * K[1][1]
    i10 = K[1][2] * K[2][0] - K[1][0] * K[2][2]
    i11 = K[0][0] * K[2][2] - K[0][2] * K[2][0]
    i12 = K[0][2] * K[1][0] - K[0][0] * K[1][2]
    i20 = K[1][0] * K[2][1] - K[1][1] * K[2][0]
    i21 = K[0][1] * K[2][0] - K[0][0] * K[2][1]
    i22 = K[0][0] * K[1][1] - K[0][1] * K[1][0]
    det = K[0][0] * i00 + K[0][1] * i10 + K[0][2] * i20
    return ((i00 / det, i01 / det, i02 / det), (i10 / det, i11 / det, i12 / det),
            (i20 / det, i21 / det, i22 / det))


@njit(**_JIT)
def _solve3(M, b):
    """``M^-1 b`` for a row-stored 3x3 ``M``."""
    return _mv(_inv3(M), b)


@njit(**_JIT)
def _to_world(R, u):
    """World components of the star-frame vector ``u`` (``R = (x, y, n)``, the columns)."""
    x, y, n = R
    return ((u[0] * x[0] + u[1] * y[0]) + u[2] * n[0],
            (u[0] * x[1] + u[1] * y[1]) + u[2] * n[1],
            (u[0] * x[2] + u[1] * y[2]) + u[2] * n[2])


@njit(**_JIT)
def _store_cols(out, cols):
    """Write a column-stored 3x3 tuple matrix into the array ``out``."""
    for j in range(3):
        for i in range(3):
            out[i, j] = cols[j][i]


@njit(**_JIT)
def _store_rows(out, rows):
    for i in range(3):
        for j in range(3):
            out[i, j] = rows[i][j]


@njit(**_JIT)
def _finite(u):
    return np.isfinite(u[0]) and np.isfinite(u[1]) and np.isfinite(u[2])


# ----------------------------------------------------------------------------- kinematics

@njit(**_JIT)
def _vertex(Si, Sj, Sk):
    """Interior cosine, Fermat weight ``l_i / sin(A_i + 60 deg)`` and ``(Sj - Si) x (Sk - Si)``
    at vertex ``S_i`` of the triangle of S-joints."""
    u = _sub(Sj, Si)
    v = _sub(Sk, Si)
    lu_lv = _norm(u) * _norm(v)
    cos_a = _dot(u, v) / lu_lv
    uv = _cross(u, v)
    sin_a = _norm(uv) / lu_lv
    weight = _norm(_sub(Sk, Sj)) / (0.5 * sin_a + _SQRT3_2 * cos_a)
    return cos_a, weight, uv


@njit(**_JIT)
def _geometry(q, a, c, s):
    """Closed-form forward kinematics (``c, s`` column cosines and sines as tuples).

    Returns the star centre ``P`` (Fermat point), the frame ``R = (x, y, n)`` (its
    columns), the slides ``rho`` and the interior cosines of the S-joint triangle.
    """
    S0 = (a * c[0], a * s[0], q[0])
    S1 = (a * c[1], a * s[1], q[1])
    S2 = (a * c[2], a * s[2], q[2])
    cos0, w0, n = _vertex(S0, S1, S2)
    cos1, w1, _ = _vertex(S1, S2, S0)
    cos2, w2, _ = _vertex(S2, S0, S1)
    total = w0 + w1 + w2
    P = (((w0 * S0[0] + w1 * S1[0]) + w2 * S2[0]) / total,
         ((w0 * S0[1] + w1 * S1[1]) + w2 * S2[1]) / total,
         ((w0 * S0[2] + w1 * S1[2]) + w2 * S2[2]) / total)
    ln = _norm(n)
    n = (n[0] / ln, n[1] / ln, n[2] / ln)
    d0 = _sub(S0, P)
    rho0 = _norm(d0)
    x = (d0[0] / rho0, d0[1] / rho0, d0[2] / rho0)
    y = _cross(n, x)
    rho = (rho0, _norm(_sub(S1, P)), _norm(_sub(S2, P)))
    return P, (x, y, n), rho, (cos0, cos1, cos2)


@njit(**_JIT)
def _closure_inverses(rho, c, s):
    """``K1^-1`` and ``K2^-1`` (row-stored) of the closure solve (module docstring)."""
    K1 = ((1.0, rho[0] * s[0], -rho[0] * c[0]),
          (1.0, rho[1] * s[1], -rho[1] * c[1]),
          (1.0, rho[2] * s[2], -rho[2] * c[2]))
    K2 = ((-s[0], c[0], rho[0]),
          (-s[1], c[1], rho[1]),
          (-s[2], c[2], rho[2]))
    return _inv3(K1), _inv3(K2)


@njit(**_JIT)
def _plane(R, ci, si):
    """``ci x + si y`` (world): the leg direction ``e_i`` or, with ``(-s_i, c_i)``, ``t_i = n x e_i``."""
    x, y = R[0], R[1]
    return (ci * x[0] + si * y[0], ci * x[1] + si * y[1], ci * x[2] + si * y[2])


@njit(**_JIT)
def _leg_frames(R, c, s):
    """World leg directions ``e_i`` and their normals ``t_i = n x e_i`` in the star plane."""
    e = (_plane(R, c[0], s[0]), _plane(R, c[1], s[1]), _plane(R, c[2], s[2]))
    t = (_plane(R, -s[0], c[0]), _plane(R, -s[1], c[1]), _plane(R, -s[2], c[2]))
    return e, t


@njit(**_JIT)
def _closure(r0, r1, r2, R, e, t, K1inv, K2inv):
    """Solve ``A x = r`` for one right-hand side, the legs' world vectors ``r_i``.

    Returns the world ``v`` and ``w`` and the slide rates ``rhod`` (one per leg).
    """
    n = R[2]
    rn = (_dot(r0, n), _dot(r1, n), _dot(r2, n))
    rt = (_dot(r0, t[0]), _dot(r1, t[1]), _dot(r2, t[2]))
    a1 = _mv(K1inv, rn)  # (v_n, w_x, w_y)
    a2 = _mv(K2inv, rt)  # (v_x, v_y, w_n)
    v = _to_world(R, (a2[0], a2[1], a1[0]))
    w = _to_world(R, (a1[1], a1[2], a2[2]))
    rhod = (_dot(_sub(r0, v), e[0]), _dot(_sub(r1, v), e[1]), _dot(_sub(r2, v), e[2]))  # (r_i - v) . e_i
    return v, w, rhod


@njit(**_JIT)
def _velocity_maps(R, rho, c, s):
    """``J = A^-1 B`` column-stored (one column per joint): ``Jv, Jw`` (world) and ``Jr``
    (column j = slide rates of the three legs); also ``K1^-1, K2^-1`` and the leg frames."""
    K1inv, K2inv = _closure_inverses(rho, c, s)
    e, t = _leg_frames(R, c, s)
    z = (0.0, 0.0, 1.0)  # B selects e_z
    o = (0.0, 0.0, 0.0)
    v0, w0, r0 = _closure(z, o, o, R, e, t, K1inv, K2inv)
    v1, w1, r1 = _closure(o, z, o, R, e, t, K1inv, K2inv)
    v2, w2, r2 = _closure(o, o, z, R, e, t, K1inv, K2inv)
    return (v0, v1, v2), (w0, w1, w2), (r0, r1, r2), K1inv, K2inv, e, t


@njit(**_JIT)
def _rate_rhs(e, we, wj, rho_i, rhod_i, jr_ij):
    """Leg ``i``, joint ``j`` right-hand side of ``A Jd = -Ad J``:
    ``rhod_i (e_i x Jw_j) + rho_i ((w x e_i) x Jw_j) - (w x e_i) Jr_ij``."""
    a = _cross(e, wj)
    b = _cross(we, wj)
    return (rhod_i * a[0] + rho_i * b[0] - we[0] * jr_ij,
            rhod_i * a[1] + rho_i * b[1] - we[1] * jr_ij,
            rhod_i * a[2] + rho_i * b[2] - we[2] * jr_ij)


@njit(**_JIT)
def _rate_column(j, rhod, rho, Jw, Jr, R, e, t, we, K1inv, K2inv):
    """Column ``j`` of ``Jd = -A^-1 Ad J``: ``Jdv_j, Jdw_j, Jdr_j``."""
    wj = Jw[j]
    return _closure(_rate_rhs(e[0], we[0], wj, rho[0], rhod[0], Jr[j][0]),
                    _rate_rhs(e[1], we[1], wj, rho[1], rhod[1], Jr[j][1]),
                    _rate_rhs(e[2], we[2], wj, rho[2], rhod[2], Jr[j][2]), R, e, t, K1inv, K2inv)


@njit(**_JIT)
def _rate_maps(dq, rho, Jw, Jr, R, e, t, K1inv, K2inv):
    """``Jdv, Jdw, Jdr`` (column-stored, world), DESIGN: ``Jd = -A^-1 Ad J``."""
    omega = _combine(Jw, dq)  # star angular velocity
    rhod = _combine(Jr, dq)   # slide rates
    we = (_cross(omega, e[0]), _cross(omega, e[1]), _cross(omega, e[2]))  # w x e_i
    dv0, dw0, dr0 = _rate_column(0, rhod, rho, Jw, Jr, R, e, t, we, K1inv, K2inv)
    dv1, dw1, dr1 = _rate_column(1, rhod, rho, Jw, Jr, R, e, t, we, K1inv, K2inv)
    dv2, dw2, dr2 = _rate_column(2, rhod, rho, Jw, Jr, R, e, t, we, K1inv, K2inv)
    return (dv0, dv1, dv2), (dw0, dw1, dw2), (dr0, dr1, dr2)


# ----------------------------------------------------------------------------- dynamics

@njit(**_JIT)
def _world_inertia(R, I):
    """``I_w = R I R^T`` (row-stored; ``R`` by columns, ``I`` by rows)."""
    Rrows = ((R[0][0], R[1][0], R[2][0]), (R[0][1], R[1][1], R[2][1]), (R[0][2], R[1][2], R[2][2]))
    I_cols = ((I[0][0], I[1][0], I[2][0]), (I[0][1], I[1][1], I[2][1]), (I[0][2], I[1][2], I[2][2]))
    RI = (_mv(I_cols, Rrows[0]), _mv(I_cols, Rrows[1]), _mv(I_cols, Rrows[2]))  # rows of R I
    return (_mv(Rrows, RI[0]), _mv(Rrows, RI[1]), _mv(Rrows, RI[2]))


@njit(**_JIT)
def _gram(A, Ad, m, B, D):
    """``m A^T Ad + B^T D`` (row-stored) for column-stored ``A, Ad, B, D``."""
    return ((m * _dot(A[0], Ad[0]) + _dot(B[0], D[0]), m * _dot(A[0], Ad[1]) + _dot(B[0], D[1]),
             m * _dot(A[0], Ad[2]) + _dot(B[0], D[2])),
            (m * _dot(A[1], Ad[0]) + _dot(B[1], D[0]), m * _dot(A[1], Ad[1]) + _dot(B[1], D[1]),
             m * _dot(A[1], Ad[2]) + _dot(B[1], D[2])),
            (m * _dot(A[2], Ad[0]) + _dot(B[2], D[0]), m * _dot(A[2], Ad[1]) + _dot(B[2], D[1]),
             m * _dot(A[2], Ad[2]) + _dot(B[2], D[2])))


@njit(**_JIT)
def _mass_gravity(Jv, Jw, Iw, masses):
    """``M = m_leg I_3 + m_star Jv^T Jv + Jw^T I_w Jw`` (row-stored), the columns
    ``I_w Jw_j`` and ``G = g (m_leg [1,1,1] + m_star Jv^T e_z)``."""
    m_leg, m_star, g = masses
    IwJw = (_mv(Iw, Jw[0]), _mv(Iw, Jw[1]), _mv(Iw, Jw[2]))
    M = _gram(Jv, Jv, m_star, Jw, IwJw)
    M = ((M[0][0] + m_leg, M[0][1], M[0][2]), (M[1][0], M[1][1] + m_leg, M[1][2]),
         (M[2][0], M[2][1], M[2][2] + m_leg))
    G = (g * (m_leg + m_star * Jv[0][2]), g * (m_leg + m_star * Jv[1][2]), g * (m_leg + m_star * Jv[2][2]))
    return M, IwJw, G


@njit(**_JIT)
def _model(q, dq, a, c, s, I, masses):
    """``M, C, G`` (row-stored tuples) and the pose ``P, R, rho, cosines`` at ``(q, dq)``."""
    P, R, rho, cosines = _geometry(q, a, c, s)
    Jv, Jw, Jr, K1inv, K2inv, e, t = _velocity_maps(R, rho, c, s)
    Jdv, Jdw, _ = _rate_maps(dq, rho, Jw, Jr, R, e, t, K1inv, K2inv)
    Iw = _world_inertia(R, I)
    omega = _combine(Jw, dq)
    M, IwJw, G = _mass_gravity(Jv, Jw, Iw, masses)
    # C = m_star Jv^T Jdv + Jw^T (I_w Jdw + [w]x I_w Jw)
    D = (_add(_mv(Iw, Jdw[0]), _cross(omega, IwJw[0])),
         _add(_mv(Iw, Jdw[1]), _cross(omega, IwJw[1])),
         _add(_mv(Iw, Jdw[2]), _cross(omega, IwJw[2])))
    C = _gram(Jv, Jdv, masses[1], Jw, D)
    return M, C, G, P, R, rho, cosines


@njit(**_JIT)
def _bias_rhs(omega, we, rho_i, rhod_i):
    """Leg right-hand side of the acceleration analysis, ``-(2 rhod_i (w x e_i) + rho_i w x (w x e_i))``."""
    b = _cross(omega, we)
    return (-(2.0 * rhod_i * we[0] + rho_i * b[0]),
            -(2.0 * rhod_i * we[1] + rho_i * b[1]),
            -(2.0 * rhod_i * we[2] + rho_i * b[2]))


@njit(**_JIT)
def _bias(q, dq, a, c, s, I, masses):
    """``M`` and ``h = C dq + G`` (row-stored / tuple) from one bias solve."""
    m_star = masses[1]
    _, R, rho, _ = _geometry(q, a, c, s)
    Jv, Jw, Jr, K1inv, K2inv, e, t = _velocity_maps(R, rho, c, s)
    omega = _combine(Jw, dq)
    rhod = _combine(Jr, dq)
    we = (_cross(omega, e[0]), _cross(omega, e[1]), _cross(omega, e[2]))  # w x e_i
    # A xdd = B qdd - b: the bias solve gives the velocity-product accelerations of P and w
    acc_v, acc_w, _ = _closure(_bias_rhs(omega, we[0], rho[0], rhod[0]), _bias_rhs(omega, we[1], rho[1], rhod[1]),
                               _bias_rhs(omega, we[2], rho[2], rhod[2]), R, e, t, K1inv, K2inv)
    Iw = _world_inertia(R, I)
    M, _, G = _mass_gravity(Jv, Jw, Iw, masses)
    # h = m_star Jv^T acc_v + Jw^T (I_w acc_w + w x I_w w) + G
    u = _add(_mv(Iw, acc_w), _cross(omega, _mv(Iw, omega)))
    h = ((m_star * _dot(Jv[0], acc_v) + _dot(Jw[0], u)) + G[0],
         (m_star * _dot(Jv[1], acc_v) + _dot(Jw[1], u)) + G[1],
         (m_star * _dot(Jv[2], acc_v) + _dot(Jw[2], u)) + G[2])
    return M, h


@njit(**_JIT)
def _acc(q, dq, tau, a, c, s, I, masses):
    """Forward dynamics ``ddq = M^-1 (tau - h)`` on tuples."""
    M, h = _bias(q, dq, a, c, s, I, masses)
    return _solve3(M, _sub(tau, h))


@njit(**_JIT)
def _rk4(q, dq, tau, ddq0, dt, a, c, s, I, masses):
    """One classical Runge-Kutta step of length ``dt`` with zero-order-hold ``tau``, on tuples;
    ``ddq0`` is the acceleration at the start of the step (often already known)."""
    half = 0.5 * dt
    k1q, k1v = dq, ddq0
    q2, v2 = _axpy(q, half, k1q), _axpy(dq, half, k1v)
    k2q, k2v = v2, _acc(q2, v2, tau, a, c, s, I, masses)
    q3, v3 = _axpy(q, half, k2q), _axpy(dq, half, k2v)
    k3q, k3v = v3, _acc(q3, v3, tau, a, c, s, I, masses)
    q4, v4 = _axpy(q, dt, k3q), _axpy(dq, dt, k3v)
    k4q, k4v = v4, _acc(q4, v4, tau, a, c, s, I, masses)
    sixth = dt / 6.0
    q_new = (q[0] + sixth * (((k1q[0] + 2.0 * k2q[0]) + 2.0 * k3q[0]) + k4q[0]),
             q[1] + sixth * (((k1q[1] + 2.0 * k2q[1]) + 2.0 * k3q[1]) + k4q[1]),
             q[2] + sixth * (((k1q[2] + 2.0 * k2q[2]) + 2.0 * k3q[2]) + k4q[2]))
    dq_new = (dq[0] + sixth * (((k1v[0] + 2.0 * k2v[0]) + 2.0 * k3v[0]) + k4v[0]),
              dq[1] + sixth * (((k1v[1] + 2.0 * k2v[1]) + 2.0 * k3v[1]) + k4v[1]),
              dq[2] + sixth * (((k1v[2] + 2.0 * k2v[2]) + 2.0 * k3v[2]) + k4v[2]))
    return q_new, dq_new


# ----------------------------------------------------------------------------- workspace

@njit(**_JIT)
def _in_stroke(q, limits):
    for i in range(3):
        if not (limits[0] <= q[i] <= limits[1]):
            return False
    return True


@njit(**_JIT)
def _in_workspace(q, rho, cosines, limits):
    """:func:`workspace_ok` given the pose at ``q``."""
    if not _in_stroke(q, limits):
        return False
    for i in range(3):
        if not (cosines[i] >= limits[3]):
            return False
    for i in range(3):
        if not (rho[i] <= limits[2]):
            return False
    return True


@njit(**_JIT)
def workspace_ok(q, a, cth, sth, limits):
    """``limits = (q_low, q_high, rho_max, cos_min)``: strokes, arm length and the smallest
    allowed cosine of an interior angle. False for any non-finite ``q``."""
    if not _in_stroke(q, limits):
        return False
    _, _, rho, cosines = _geometry(q, a, _vec(cth), _vec(sth))
    return _in_workspace(q, rho, cosines, limits)


# ----------------------------------------------------------------------------- batches

@njit(**_JIT)
def batch_pose(Q, a, cth, sth):
    n = Q.shape[0]
    c, s = _vec(cth), _vec(sth)
    P = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    rho = np.empty((n, 3))
    for k in range(n):
        Pk, Rk, rk, _ = _geometry(Q[k], a, c, s)
        for i in range(3):
            P[k, i] = Pk[i]
            rho[k, i] = rk[i]
        _store_cols(R[k], Rk)
    return P, R, rho


@njit(**_JIT)
def batch_interior_cosines(Q, a, cth, sth):
    c, s = _vec(cth), _vec(sth)
    cos = np.empty((Q.shape[0], 3))
    for k in range(Q.shape[0]):
        _, _, _, ck = _geometry(Q[k], a, c, s)
        for i in range(3):
            cos[k, i] = ck[i]
    return cos


@njit(**_JIT)
def batch_workspace_ok(Q, a, cth, sth, limits):
    ok = np.empty(Q.shape[0], dtype=np.bool_)
    for k in range(Q.shape[0]):
        ok[k] = workspace_ok(Q[k], a, cth, sth, limits)
    return ok


@njit(**_JIT)
def batch_jacobian(Q, a, cth, sth):
    n = Q.shape[0]
    c, s = _vec(cth), _vec(sth)
    J = np.empty((n, 9, 3))
    for k in range(n):
        _, R, rho, _ = _geometry(Q[k], a, c, s)
        Jv, Jw, Jr, _, _, _, _ = _velocity_maps(R, rho, c, s)
        _store_cols(J[k, 0:3], Jv)
        _store_cols(J[k, 3:6], Jw)
        _store_cols(J[k, 6:9], Jr)
    return J


@njit(**_JIT)
def batch_jacobian_rate(Q, DQ, a, cth, sth):
    n = Q.shape[0]
    c, s = _vec(cth), _vec(sth)
    Jd = np.empty((n, 9, 3))
    for k in range(n):
        _, R, rho, _ = _geometry(Q[k], a, c, s)
        _, Jw, Jr, K1inv, K2inv, e, t = _velocity_maps(R, rho, c, s)
        Jdv, Jdw, Jdr = _rate_maps(_vec(DQ[k]), rho, Jw, Jr, R, e, t, K1inv, K2inv)
        _store_cols(Jd[k, 0:3], Jdv)
        _store_cols(Jd[k, 3:6], Jdw)
        _store_cols(Jd[k, 6:9], Jdr)
    return Jd


@njit(**_JIT)
def batch_model(Q, DQ, a, cth, sth, inertia, masses):
    n = Q.shape[0]
    M = np.empty((n, 3, 3))
    C = np.empty((n, 3, 3))
    G = np.empty((n, 3))
    c, s, I, ms = _vec(cth), _vec(sth), _rows(inertia), _vec(masses)
    for k in range(n):
        Mk, Ck, Gk, _, _, _, _ = _model(_vec(Q[k]), _vec(DQ[k]), a, c, s, I, ms)
        _store_rows(M[k], Mk)
        _store_rows(C[k], Ck)
        for i in range(3):
            G[k, i] = Gk[i]
    return M, C, G


@njit(**_JIT)
def batch_bias_force(Q, DQ, a, cth, sth, inertia, masses):
    n = Q.shape[0]
    M = np.empty((n, 3, 3))
    h = np.empty((n, 3))
    c, s, I, ms = _vec(cth), _vec(sth), _rows(inertia), _vec(masses)
    for k in range(n):
        Mk, hk = _bias(_vec(Q[k]), _vec(DQ[k]), a, c, s, I, ms)
        _store_rows(M[k], Mk)
        for i in range(3):
            h[k, i] = hk[i]
    return M, h


@njit(**_JIT)
def _step_sample(k, Q, DQ, TAU, M0, C0, G0, step, substeps, a, h, cth, sth, inertia, masses, limits,
                 Qn, DQn, M, C, G, tip, ok):
    """:func:`batch_step` for sample ``k``: reads row ``k`` of the inputs, writes row ``k``
    of the outputs."""
    c, s, I, ms = _vec(cth), _vec(sth), _rows(inertia), _vec(masses)
    q = _vec(Q[k])
    dq = _vec(DQ[k])
    tau = _vec(TAU[k])
    ddq0 = _solve3(_rows(M0[k]), _sub(_sub(tau, _mv(_rows(C0[k]), dq)), _vec(G0[k])))
    for sub in range(substeps):
        if sub > 0:
            ddq0 = _acc(q, dq, tau, a, c, s, I, ms)
        q, dq = _rk4(q, dq, tau, ddq0, step, a, c, s, I, ms)
    Mk, Ck, Gk, P, R, rho, cosines = _model(q, dq, a, c, s, I, ms)
    n = R[2]
    for i in range(3):
        Qn[k, i] = q[i]
        DQn[k, i] = dq[i]
        G[k, i] = Gk[i]
        tip[k, i] = P[i] - h * n[i]
    _store_rows(M[k], Mk)
    _store_rows(C[k], Ck)
    ok[k] = (_in_workspace(q, rho, cosines, limits) and _finite(dq)
             and _finite(Mk[0]) and _finite(Mk[1]) and _finite(Mk[2])
             and _finite(Ck[0]) and _finite(Ck[1]) and _finite(Ck[2]) and _finite(Gk))


@njit(**_JIT)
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
        _step_sample(k, Q, DQ, TAU, M0, C0, G0, step, substeps, a, h, cth, sth, inertia, masses, limits,
                     Qn, DQn, M, C, G, tip, ok)
    return Qn, DQn, M, C, G, tip, ok
