"""The control tick's arithmetic compiled with numba: the formulas of trajectory, pose, model, tension and joint as
scalar loops over small arrays, so that a tick costs microseconds instead of numpy's per-call overhead.

Each function writes into arrays it is given and is checked against the numpy functions it stands for
(tests/test_control_kernel.py): trajectory.QuinticTrajectory.coordinates, pose.rotation and
angular_velocity_acceleration, model.inverse_dynamics, tension.null_space_split (here a Householder QR) with
the basis alignment of TensionDistributor, control.joint_reference, joint.pid_step and joint.motor_command.
Units as there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.runtime.igem_kernel import igem_into


@njit(cache=True)
def quintic_coordinates(poses, starts, t, x, dx, ddx):
    """Pose coordinates (6,) at trajectory time t and their two time derivatives, into x, dx, ddx."""
    n = starts.shape[0]
    if t <= 0.0 or t >= starts[n - 1]:
        row = 0 if t <= 0.0 else n - 1
        for i in range(6):
            x[i], dx[i], ddx[i] = poses[row, i], 0.0, 0.0
        return
    k = np.searchsorted(starts, t, side="right") - 1
    k = min(k, n - 2)
    span = starts[k + 1] - starts[k]
    s = (t - starts[k]) / span
    s2 = s * s
    q = s2 * s * (10 - 15 * s + 6 * s2)
    dq = 30 * s2 * (1 - s) ** 2
    ddq = 60 * s * (1 - s) * (1 - 2 * s)
    for i in range(6):
        delta = poses[k + 1, i] - poses[k, i]
        x[i] = poses[k, i] + q * delta
        dx[i] = (dq / span) * delta
        ddx[i] = (ddq / span**2) * delta


@njit(cache=True)
def time_scaled(dx, ddx, rate, rate_dot):
    """dx/dt = x' rate, d2x/dt2 = x'' rate^2 + x' rate_dot, in place."""
    for i in range(dx.shape[0]):
        ddx[i] = ddx[i] * rate * rate + dx[i] * rate_dot
        dx[i] = dx[i] * rate


@njit(cache=True)
def rotation_into(a, b, c, r):
    """R = Rz(c) Ry(b) Rx(a) into r (3, 3)."""
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    r[0, 0], r[0, 1], r[0, 2] = cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa
    r[1, 0], r[1, 1], r[1, 2] = sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa
    r[2, 0], r[2, 1], r[2, 2] = -sb, cb * sa, cb * ca


@njit(cache=True)
def angular_rates(angles, rates, accels, omega, omega_dot):
    """omega = E rates and d(omega)/dt = E accels + dE rates (pose.angular_velocity_acceleration), in place."""
    b, c = angles[1], angles[2]
    db, dc = rates[1], rates[2]
    cb, sb, cc, sc = math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    e = np.array([[cb * cc, -sc, 0.0], [cb * sc, cc, 0.0], [-sb, 0.0, 1.0]])
    de = np.array([[-sb * cc * db - cb * sc * dc, -cc * dc, 0.0],
                   [-sb * sc * db + cb * cc * dc, -sc * dc, 0.0],
                   [-cb * db, 0.0, 0.0]])
    for i in range(3):
        omega[i] = e[i, 0] * rates[0] + e[i, 1] * rates[1] + e[i, 2] * rates[2]
        omega_dot[i] = (e[i, 0] * accels[0] + e[i, 1] * accels[1] + e[i, 2] * accels[2]
                        + (de[i, 0] * rates[0] + de[i, 1] * rates[1] + de[i, 2] * rates[2]))


@njit(cache=True)
def rotated(rot, body, x0, x1, x2):
    """(R B R^T) x for a 3x3 rotation R and 3x3 body matrix B, as R (B (R^T x)), in scalars."""
    y0 = rot[0, 0] * x0 + rot[1, 0] * x1 + rot[2, 0] * x2
    y1 = rot[0, 1] * x0 + rot[1, 1] * x1 + rot[2, 1] * x2
    y2 = rot[0, 2] * x0 + rot[1, 2] * x1 + rot[2, 2] * x2
    z0 = body[0, 0] * y0 + body[0, 1] * y1 + body[0, 2] * y2
    z1 = body[1, 0] * y0 + body[1, 1] * y1 + body[1, 2] * y2
    z2 = body[2, 0] * y0 + body[2, 1] * y1 + body[2, 2] * y2
    return (rot[0, 0] * z0 + rot[0, 1] * z1 + rot[0, 2] * z2, rot[1, 0] * z0 + rot[1, 1] * z1 + rot[1, 2] * z2,
            rot[2, 0] * z0 + rot[2, 1] * z1 + rot[2, 2] * z2)


@njit(cache=True)
def inverse_dynamics_into(mass, gravity, inertia_body, rot, accel, omega, omega_dot, w):
    """w_ext of eq. (4) into w (6,): m a + m g e_z; I dw + w x (I w), I = R I_b R^T."""
    for i in range(3):
        w[i] = mass * accel[i]
    w[2] += mass * gravity
    iw0, iw1, iw2 = rotated(rot, inertia_body, omega[0], omega[1], omega[2])
    idw0, idw1, idw2 = rotated(rot, inertia_body, omega_dot[0], omega_dot[1], omega_dot[2])
    w[3] = idw0 + (omega[1] * iw2 - omega[2] * iw1)
    w[4] = idw1 + (omega[2] * iw0 - omega[0] * iw2)
    w[5] = idw2 + (omega[0] * iw1 - omega[1] * iw0)


@njit(cache=True)
def desired_into(poses, starts, t, rate, rate_dot, mass, gravity, inertia_body, sw, ax, rad, post, anc_b,
                 x, twist, accel, rot, anchors, exits, u, free, length, w, w_ext):
    """A tick's desired motion, its IGEM and w_ext in one call: quintic_coordinates at trajectory time t, time_scaled
    by rate and rate_dot, rotation_into, angular_rates, igem_into and inverse_dynamics_into, in that order. Into x (6,)
    the pose coordinates (m, rad), twist (6,) the velocity and omega, accel (6,) the acceleration and omega_dot,
    rot (3, 3), the Geometry arrays (igem_into's) and w_ext (6,)."""
    dx, ddx = np.empty(6), np.empty(6)
    quintic_coordinates(poses, starts, t, x, dx, ddx)
    if rate != 1.0 or rate_dot != 0.0:
        time_scaled(dx, ddx, rate, rate_dot)
    rotation_into(x[3], x[4], x[5], rot)
    angular_rates(x[3:], dx[3:], ddx[3:], twist[3:], accel[3:])
    for i in range(3):
        twist[i], accel[i] = dx[i], ddx[i]
    igem_into(sw, ax, rad, post, anc_b, x[:3], rot, anchors, exits, u, free, length, w)
    inverse_dynamics_into(mass, gravity, inertia_body, rot, accel[:3], twist[3:], accel[3:], w_ext)


@njit(cache=True)
def polar_2x2(m):
    """The orthogonal matrix nearest to the 2x2 matrix m (its polar factor): a rotation if det m > 0, else a
    reflection; what a @ bt of the SVD m = a s bt gives."""
    x, y = 0.5 * (m[0, 0] + m[1, 1]), 0.5 * (m[1, 0] - m[0, 1])      # the similarity part [[x, -y], [y, x]]
    u, v = 0.5 * (m[0, 0] - m[1, 1]), 0.5 * (m[0, 1] + m[1, 0])      # the anti-similarity part [[u, v], [v, -u]]
    out = np.empty((2, 2))
    if x * x + y * y >= u * u + v * v:
        h = math.sqrt(x * x + y * y)
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = x / h, -y / h, y / h, x / h
    else:
        h = math.sqrt(u * u + v * v)
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = u / h, v / h, v / h, -u / h
    return out


CONSTS = ("stiffness", "l_ref", "drum_radius", "winch_inertia", "friction_coulomb", "friction_viscous", "torque_max")
STATE = ("l_dot", "stretch", "integral", "q_prev", "velocity")      # rows of joint_tick's state
OUT = ("q_d", "qd_d", "qdd_d", "gamma_c", "torque")                 # rows of its output


@njit(cache=True)
def joint_tick(length, w, twist, tau_d, q, q_offset, q_offset_rate, scale, consts, gains, state, started, out,
               saturated):
    """One tick of control.joint_reference (+ the release offset), joint.pid_step and joint.motor_command.

    In: the IGEM's length (m,) and W (6, m) at the desired pose, the desired twist (6,), tau_d (m,), q (m,)
    measured, the safety action's offset, its rate and the corrector scale (m,); consts (CONSTS, m) from the
    robot; gains = [dt, kp, ki, kd, alpha, integral_limit]. State (STATE, m) updated in place; started:
    the state holds a previous tick. Out, in place: out (OUT, m) and which cables saturated."""
    dt, kp, ki, kd, alpha, integral_limit = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    m = length.shape[0]
    for i in range(m):
        stiffness, l_ref, drum, inertia = consts[0, i], consts[1, i], consts[2, i], consts[3, i]
        f_s, f_v, torque_max = consts[4, i], consts[5, i], consts[6, i]
        l_u = length[i] / (1.0 + tau_d[i] / stiffness)
        stretch = length[i] - l_u
        l_dot = 0.0
        for j in range(6):
            l_dot += w[j, i] * twist[j]
        prev_l_dot = state[0, i] if started else l_dot
        prev_stretch = state[1, i] if started else stretch
        l_ddot = (l_dot - prev_l_dot) / dt
        s_dot = (stretch - prev_stretch) / dt
        state[0, i], state[1, i] = l_dot, stretch
        q_d = (l_ref - l_u) / drum + q_offset[i]
        qd_d = -(l_dot - s_dot) / drum + q_offset_rate[i]
        qdd_d = -l_ddot / drum
        v = state[4, i] + alpha * ((q[i] - state[3, i]) / dt - state[4, i]) if started else 0.0
        e = q_d - q[i]
        step = 0.0 if scale[i] < 1.0 else e * dt
        integ = min(max(state[2, i] + step, -integral_limit), integral_limit)
        accel = qdd_d + kd * (qd_d - v) + kp * e + ki * integ
        sign = 1.0 if qd_d > 0.0 else (-1.0 if qd_d < 0.0 else 0.0)
        g = inertia * accel + f_s * sign + f_v * qd_d
        state[2, i], state[3, i], state[4, i] = integ, q[i], v
        raw = drum * tau_d[i] + scale[i] * g
        cmd = 0.0 if math.isnan(raw) else min(max(raw, -torque_max), torque_max)
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = q_d, qd_d, qdd_d, g, cmd
        saturated[i] = cmd != raw


@njit(cache=True)
def _align_2(raw, prev):
    """raw (m, 2) <- raw polar(raw^T prev): the orthonormal basis of raw's span nearest to prev (m, 2), in place,
    the 2x2 products in scalars (numba's @ calls BLAS)."""
    g = np.zeros((2, 2))
    for i in range(raw.shape[0]):
        for a in range(2):
            for b in range(2):
                g[a, b] += raw[i, a] * prev[i, b]
    r = polar_2x2(g)
    for i in range(raw.shape[0]):
        x0, x1 = raw[i, 0], raw[i, 1]
        raw[i, 0], raw[i, 1] = x0 * r[0, 0] + x1 * r[1, 0], x0 * r[0, 1] + x1 * r[1, 1]


@njit(cache=True)
def tension_split(w, w_ext, tau_min, tau_max, prev, has_prev, tau_p, basis):
    """tau_p = -W^+ w_ext and an orthonormal basis of ker W aligned to `prev` (when has_prev), by a Householder
    QR of W^T (m, 6), into tau_p and basis. Returns 1 when tau_p is within [tau_min, tau_max] (the exact
    optimum: no QP needed), 0 when the QP must run, -1 for a model that is not finite, -2 for a W of lower rank.
    A null space of another dimension than 2 is not aligned (the caller does it: no LAPACK in the kernel, whose
    cache load would then import scipy's)."""
    rows, m = w.shape
    for j in range(rows):
        if not math.isfinite(w_ext[j]):
            return -1
        for i in range(m):
            if not math.isfinite(w[j, i]):
                return -1
    a = w.T.copy()                       # (m, rows), reduced to R in place
    vs = np.zeros((rows, m))
    for j in range(rows):
        norm = 0.0
        for i in range(j, m):
            norm += a[i, j] * a[i, j]
        norm = math.sqrt(norm)
        alpha = -norm if a[j, j] >= 0.0 else norm
        vnorm = 0.0
        for i in range(j, m):
            vs[j, i] = a[i, j]
        vs[j, j] -= alpha
        for i in range(j, m):
            vnorm += vs[j, i] * vs[j, i]
        vnorm = math.sqrt(vnorm)
        if vnorm > 0.0:
            for i in range(j, m):
                vs[j, i] /= vnorm
            for c in range(j, rows):
                dot = 0.0
                for i in range(j, m):
                    dot += vs[j, i] * a[i, c]
                for i in range(j, m):
                    a[i, c] -= 2.0 * vs[j, i] * dot
    big, small = 0.0, math.inf
    for j in range(rows):
        big, small = max(big, abs(a[j, j])), min(small, abs(a[j, j]))
    if small < 1e-9 * big:
        return -2
    q = np.eye(m)                        # Q = H_0 H_1 ... H_{rows-1}, applied to I from the right end
    for j in range(rows - 1, -1, -1):
        for c in range(m):
            dot = 0.0
            for i in range(j, m):
                dot += vs[j, i] * q[i, c]
            for i in range(j, m):
                q[i, c] -= 2.0 * vs[j, i] * dot
    y = np.empty(rows)                   # R^T y = w_ext (forward substitution)
    for j in range(rows):
        acc = w_ext[j]
        for k in range(j):
            acc -= a[k, j] * y[k]
        y[j] = acc / a[j, j]
    inside = True
    for i in range(m):
        acc = 0.0
        for j in range(rows):
            acc += q[i, j] * y[j]
        tau_p[i] = -acc
        inside = inside and tau_min[i] <= tau_p[i] <= tau_max[i]
    raw = q[:, rows:].copy()
    if has_prev and raw.shape[1] == 2:
        _align_2(raw, prev)
    basis[:, :] = raw
    return 1 if inside else 0


@njit(cache=True)
def _within(a0, a1, b, m, x0, x1, tol):
    """(x0, x1) meets the first m half-planes a0 x0 + a1 x1 <= b + tol."""
    for j in range(m):  # noqa: SIM110 (a loop numba compiles to a loop)
        if a0[j] * x0 + a1[j] * x1 > b[j] + tol:
            return False
    return True


@njit(cache=True)
def min_norm_2d(basis, lo, hi, tol, lam):
    """argmin ||lam|| s.t. lo <= basis @ lam <= hi (basis (n, 2), N), into lam (2,); False when no lam is
    feasible (within tol). The feasible set is a convex polygon: the optimum is the origin, the origin's projection
    on a constraint line, or a vertex (two lines); every candidate is checked against all 2n constraints. The same
    enumeration as hil.runtime.exact_tension.exact_min_norm, the tests' reference."""
    n = basis.shape[0]
    m = 2 * n
    a0 = np.empty(m)
    a1 = np.empty(m)
    b = np.empty(m)
    for i in range(n):
        a0[i], a1[i], b[i] = basis[i, 0], basis[i, 1], hi[i]
        a0[n + i], a1[n + i], b[n + i] = -basis[i, 0], -basis[i, 1], -lo[i]
    best = np.inf
    x0 = 0.0
    x1 = 0.0
    # The origin, then every line's foot of the perpendicular from it.
    for k in range(-1, m):
        if k < 0:
            c0 = 0.0
            c1 = 0.0
        else:
            nn = a0[k] * a0[k] + a1[k] * a1[k]
            if nn < 1e-14:
                continue
            c0 = a0[k] * b[k] / nn
            c1 = a1[k] * b[k] / nn
        norm = c0 * c0 + c1 * c1
        if norm >= best:
            continue
        if _within(a0, a1, b, m, c0, c1, tol):
            best, x0, x1 = norm, c0, c1
            if k < 0:
                lam[0] = 0.0
                lam[1] = 0.0
                return True
    for i in range(m):
        for k in range(i + 1, m):
            det = a0[i] * a1[k] - a1[i] * a0[k]
            if abs(det) < 1e-12:
                continue
            c0 = (b[i] * a1[k] - a1[i] * b[k]) / det
            c1 = (a0[i] * b[k] - b[i] * a0[k]) / det
            norm = c0 * c0 + c1 * c1
            if norm >= best:
                continue
            if _within(a0, a1, b, m, c0, c1, tol):
                best, x0, x1 = norm, c0, c1
    lam[0] = x0
    lam[1] = x1
    return best < np.inf


@njit(cache=True)
def least_vertex_2d(basis, tau_p, tau_min, tau_max, lowered, tol, lam):
    """The vertex of {tau_min <= tau_p + basis lam <= tau_max, the upper bounds of the `lowered` cables (bool (n,))
    lifted} where the lowered cables' summed tension is least, into lam (2,); False when no vertex is feasible
    (within tol, N). Vertices in the order of tension.least_tensions_reference, the first of equal ones kept."""
    n = basis.shape[0]
    a0 = np.empty(2 * n)
    a1 = np.empty(2 * n)
    b = np.empty(2 * n)
    m = 0
    c0 = 0.0
    c1 = 0.0
    for i in range(n):
        if lowered[i]:
            c0 += basis[i, 0]
            c1 += basis[i, 1]
        else:
            a0[m], a1[m], b[m] = basis[i, 0], basis[i, 1], tau_max[i] - tau_p[i]
            m += 1
    for i in range(n):
        a0[m], a1[m], b[m] = -basis[i, 0], -basis[i, 1], tau_p[i] - tau_min[i]
        m += 1
    best = np.inf
    found = False
    for i in range(m):
        for k in range(i + 1, m):
            det = a0[i] * a1[k] - a1[i] * a0[k]
            if abs(det) <= 1e-12:
                continue
            x0 = (b[i] * a1[k] - b[k] * a1[i]) / det
            x1 = (a0[i] * b[k] - a0[k] * b[i]) / det
            value = c0 * x0 + c1 * x1
            if value >= best:
                continue
            if _within(a0, a1, b, m, x0, x1, tol):
                best, found = value, True
                lam[0] = x0
                lam[1] = x1
    return found


@njit(cache=True)
def held_into(q, age, q_d, qd_d, step, max_age, held_error, out):
    """control.Controller.held_sample: out (m,) rad the drum angles to use, from samples q (m,) rad age (m,) s old,
    the last tick's reference q_d (m,) rad and its rate qd_d (m,) rad/s carried `step` s forward. A fresh sample
    (age <= max_age s) is used as it is and its tracking error kept in held_error (m,); a stale one is replaced by
    the reference less that kept error. Returns whether every sample was fresh."""
    fresh_all = True
    for i in range(q.shape[0]):
        predicted = q_d[i] + qd_d[i] * step
        if age[i] <= max_age:
            held_error[i] = predicted - q[i]
            out[i] = q[i]
        else:
            fresh_all = False
            out[i] = predicted - held_error[i]
    return fresh_all


@njit(cache=True)
def count_below(a, b):
    """How many a[i] < b[i] (a, b (m,))."""
    n = 0
    for i in range(a.shape[0]):
        n += a[i] < b[i]
    return n
