"""The emulated plant's inner loop, compiled with numba: cable tensions through the
swivel pulleys (with the hand's bend on one cable) and one semi-implicit Euler step
of the platform and the winches. The physics is documented in hil.plant; this is
the same model written as scalar loops so that a 1 kHz tick with substeps costs
microseconds instead of numpy's per-call overhead on 8-element arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.runtime.igem_kernel import pulley1


@njit(cache=True)
def _residual(x, origin, dvec, ex, ey, ez, anchor, arc0, l_u, es, k, c, delta, delta_rate, x_prev, h, f_max):
    px, py, pz = origin[0] + x * dvec[0], origin[1] + x * dvec[1], origin[2] + x * dvec[2]
    e1x, e1y, e1z = ex - px, ey - py, ez - pz
    e2x, e2y, e2z = anchor[0] - px, anchor[1] - py, anchor[2] - pz
    n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    n2 = math.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)
    strain = (arc0 + n1 + n2 - l_u) / l_u
    tau = es * strain if strain > 0.0 else 0.0
    hand = min(k * (delta - x) + c * (delta_rate - (x - x_prev) / h), f_max)   # the person gives way at f_max
    pull = (e1x / n1 + e2x / n2) * dvec[0] + (e1y / n1 + e2y / n2) * dvec[1] + (e1z / n1 + e2z / n2) * dvec[2]
    return hand + tau * pull, max(hand, 0.0)


@njit(cache=True)
def contact_point(i, anchor, sw, ax, rad, post, l_ref, drum, es, q, origin, dvec, delta, delta_rate, x_prev,
                  k, c, h, f_max):
    """Where the hand holds cable i (see hil.plant.Plant): (touching, x, force)."""
    ex, ey, ez, ux, uy, uz, _, _ = pulley1(sw[i], ax[i], rad[i], anchor[0], anchor[1], anchor[2])
    rx, ry, rz = origin[0] - ex, origin[1] - ey, origin[2] - ez
    along = rx * ux + ry * uy + rz * uz
    x_free = -((rx - along * ux) * dvec[0] + (ry - along * uy) * dvec[1] + (rz - along * uz) * dvec[2])
    if delta <= x_free:
        return False, x_free, 0.0
    xb = max(x_prev, x_free)
    ex, ey, ez, _, _, _, _, arc = pulley1(sw[i], ax[i], rad[i], origin[0] + xb * dvec[0],
                                           origin[1] + xb * dvec[1], origin[2] + xb * dvec[2])
    arc0 = post[i] + arc
    l_u = l_ref[i] - drum[i] * q[i]
    lo, hi = x_free, delta
    f_lo, _ = _residual(lo, origin, dvec, ex, ey, ez, anchor, arc0, l_u, es[i], k, c, delta, delta_rate, x_prev, h,
                        f_max)
    f_hi, _ = _residual(hi, origin, dvec, ex, ey, ez, anchor, arc0, l_u, es[i], k, c, delta, delta_rate, x_prev, h,
                        f_max)
    if f_hi >= 0.0:
        x = hi
    elif f_lo <= 0.0:
        x = lo
    else:
        side = 0
        x = lo
        for _ in range(60):
            x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
            f, _ = _residual(x, origin, dvec, ex, ey, ez, anchor, arc0, l_u, es[i], k, c, delta, delta_rate,
                             x_prev, h, f_max)
            if abs(f) < 1e-7 or hi - lo < 1e-12:
                break
            if f > 0.0:
                lo, f_lo = x, f
                if side == 1:
                    f_hi *= 0.5
                side = 1
            else:
                hi, f_hi = x, f
                if side == -1:
                    f_lo *= 0.5
                side = -1
    _, force = _residual(x, origin, dvec, ex, ey, ez, anchor, arc0, l_u, es[i], k, c, delta, delta_rate, x_prev, h,
                         f_max)
    return True, x, force


@njit(cache=True)
def evaluate(sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, p, rot, v, w, q, qd,
             c_cable, origin, dvec, delta, delta_rate, x_prev, f_max, hand_k, hand_c, h,
             tension, pull, lever):
    """Tensions, pull directions (anchor toward pulley or bend) and levers; the contact.
    c_cable < 0: no hand. Returns (touching, x, force, bend x, y, z)."""
    n = tension.shape[0]
    anchors = np.empty((n, 3))
    for j in range(n):
        for r in range(3):
            lever[j, r] = rot[r, 0] * anc_b[j, 0] + rot[r, 1] * anc_b[j, 1] + rot[r, 2] * anc_b[j, 2]
            anchors[j, r] = p[r] + lever[j, r]
    touching, x, force = False, x_prev, 0.0
    bx = by = bz = 0.0
    if c_cable >= 0:
        touching, x, force = contact_point(c_cable, anchors[c_cable], sw, ax, rad, post, l_ref, drum, es, q, origin,
                                           dvec, delta, delta_rate, x_prev, hand_k, hand_c, h, f_max)
        if touching:
            bx, by, bz = origin[0] + x * dvec[0], origin[1] + x * dvec[1], origin[2] + x * dvec[2]
    for j in range(n):
        ax_, ay_, az_ = anchors[j, 0], anchors[j, 1], anchors[j, 2]
        bent = touching and j == c_cable
        tx, ty, tz = (bx, by, bz) if bent else (ax_, ay_, az_)
        _, _, _, ux, uy, uz, free, arc = pulley1(sw[j], ax[j], rad[j], tx, ty, tz)
        length = post[j] + arc + free
        lx, ly, lz = lever[j, 0], lever[j, 1], lever[j, 2]
        vx = v[0] + w[1] * lz - w[2] * ly
        vy = v[1] + w[2] * lx - w[0] * lz
        vz = v[2] + w[0] * ly - w[1] * lx
        px, py, pz = -ux, -uy, -uz
        if bent:
            sx, sy, sz = ax_ - bx, ay_ - by, az_ - bz
            sl = math.sqrt(sx * sx + sy * sy + sz * sz)
            length += sl
            px, py, pz = -sx / sl, -sy / sl, -sz / sl
        pull[j, 0], pull[j, 1], pull[j, 2] = px, py, pz
        l_dot = -(px * vx + py * vy + pz * vz)
        l_u = l_ref[j] - drum[j] * q[j]
        strain = (length - l_u) / l_u
        rate = (l_dot + drum[j] * qd[j]) / l_u
        t = es[j] * (strain + damp_t * rate)
        tension[j] = max(t, 0.0) if strain > 0.0 else 0.0
    return touching, x, force, bx, by, bz


@njit(cache=True)
def integrate(tension, pull, lever, mass, gravity, extra_fz, ib, ib_inv, eta, eta_back, torque, drum, inertia_w,
              fc, fv, h, p, rot, v, w, q, qd):
    """One semi-implicit Euler step of the platform and the winches, in place."""
    n = tension.shape[0]
    fx = fy = fz = mx = my = mz = 0.0
    for j in range(n):
        gx, gy, gz = tension[j] * pull[j, 0], tension[j] * pull[j, 1], tension[j] * pull[j, 2]
        fx += gx
        fy += gy
        fz += gz
        mx += lever[j, 1] * gz - lever[j, 2] * gy
        my += lever[j, 2] * gx - lever[j, 0] * gz
        mz += lever[j, 0] * gy - lever[j, 1] * gx
    fz -= mass * gravity + extra_fz
    inertia = rot @ ib @ rot.T
    inverse = rot @ ib_inv @ rot.T
    lw = inertia @ w
    rhs = np.array([mx - (w[1] * lw[2] - w[2] * lw[1]), my - (w[2] * lw[0] - w[0] * lw[2]),
                    mz - (w[0] * lw[1] - w[1] * lw[0])])
    wd = inverse @ rhs
    v[0] += h * fx / mass
    v[1] += h * fy / mass
    v[2] += h * fz / mass
    for r in range(3):
        w[r] += h * wd[r]
        p[r] += h * v[r]
    ox, oy, oz = h * w[0], h * w[1], h * w[2]
    angle = math.sqrt(ox * ox + oy * oy + oz * oz)
    if angle > 1e-14:
        kx, ky, kz = ox / angle, oy / angle, oz / angle
        k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
        step = np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)
        r2 = step @ rot
        r2 = 1.5 * r2 - 0.5 * (r2 @ r2.T) @ r2
        for a in range(3):
            for b in range(3):
                rot[a, b] = r2[a, b]
    for j in range(n):
        load = drum[j] * tension[j]
        drive_in = torque[j] - load / eta - fc[j]
        drive_out = torque[j] - eta_back * load + fc[j]
        old = qd[j]
        net = 0.0
        if old > 0.0 or (old == 0.0 and drive_in > 0.0):
            net = drive_in
        if old < 0.0 or (old == 0.0 and drive_out < 0.0):
            net = drive_out
        new = (old + h * net / inertia_w[j]) / (1.0 + h * fv[j] / inertia_w[j])
        if old * new < 0.0:
            new = 0.0
        qd[j] = new
        q[j] += h * new


@njit(cache=True)
def advance_free(n_sub, sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, hand_k, hand_c, h, zero3, mass, gravity,
                 comm_weight, hang, ib, ib_inv, eta, eta_back, torque, inertia_w, fc, fv, p, rot, v, w, q, qd,
                 tension, pull, lever):
    """n_sub substeps (evaluate, then integrate) with no hand on any cable, then the tensions of the state reached:
    the same calls in the same order as hil.plant.physics.Plant.advance makes them one by one, in one dispatch."""
    for _ in range(n_sub):
        evaluate(sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, p, rot, v, w, q, qd,
                 -1, zero3, zero3, 0.0, 0.0, 0.0, 1.0, hand_k, hand_c, h, tension, pull, lever)
        dx, dy, dz = hang[0] - p[0], hang[1] - p[1], hang[2] - p[2]
        extra = comm_weight * math.sqrt(dx * dx + dy * dy + dz * dz)
        integrate(tension, pull, lever, mass, gravity, extra, ib, ib_inv, eta, eta_back, torque, drum, inertia_w,
                  fc, fv, h, p, rot, v, w, q, qd)
    evaluate(sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, p, rot, v, w, q, qd,
             -1, zero3, zero3, 0.0, 0.0, 0.0, 1.0, hand_k, hand_c, h, tension, pull, lever)


@njit(cache=True)
def measure_into(q, offsets, counts_per_rad, tension, noise, normal, tension_range, q_out, tau_out):
    """What the sensors read, into q_out and tau_out ((m,) each): encoder angles (rad) quantised to counts_per_rad
    (round half to even, np.rint's rule), tensions (N) with noise * normal added, clipped to [0, tension_range]
    (a NaN stays NaN, as np.clip leaves it)."""
    for i in range(q.shape[0]):
        q_out[i] = np.rint((q[i] + offsets[i]) * counts_per_rad) / counts_per_rad
        t = tension[i] + noise * normal[i]
        tau_out[i] = t if t != t else min(max(t, 0.0), tension_range)
