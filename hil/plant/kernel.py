"""The emulated plant's inner loop, compiled with numba: cable tensions through the
swivel pulleys (with the bend of every hand, one per cable at most) and one semi-implicit Euler step
of the platform and the winches. The physics is documented in hil.plant; this is
the same model written as scalar loops so that a 1 kHz tick with substeps costs
microseconds instead of numpy's per-call overhead on 8-element arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.runtime.control_kernel import rotated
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
             hand_on, origin, dvec, delta, delta_rate, x_prev, f_max, hand_k, hand_c, h,
             tension, pull, lever, touching, x_out, force_out, bend):
    """Tensions, pull directions (anchor toward pulley or bend) and levers; every hand's contact.

    The hands, one per cable at most (m,) each, (m, 3) for points and directions: hand_on[j] a hand on cable j;
    origin, dvec, delta, delta_rate, x_prev, f_max its contact arguments (hil.plant.Plant). Out, (m,) each:
    touching, x_out (the contact's position along dvec; x_prev where no hand), force_out (N, 0 where none) and
    bend (m, 3) (the bend point, where touching). Each hand bends its own cable; their pulls add on the platform."""
    n = tension.shape[0]
    anchors = np.empty((n, 3))
    for j in range(n):
        for r in range(3):
            lever[j, r] = rot[r, 0] * anc_b[j, 0] + rot[r, 1] * anc_b[j, 1] + rot[r, 2] * anc_b[j, 2]
            anchors[j, r] = p[r] + lever[j, r]
    for j in range(n):
        touching[j], x_out[j], force_out[j] = False, x_prev[j], 0.0
        if hand_on[j]:
            hit, x, force = contact_point(j, anchors[j], sw, ax, rad, post, l_ref, drum, es, q, origin[j], dvec[j],
                                          delta[j], delta_rate[j], x_prev[j], hand_k, hand_c, h, f_max[j])
            touching[j], x_out[j], force_out[j] = hit, x, force
            if hit:
                for r in range(3):
                    bend[j, r] = origin[j, r] + x * dvec[j, r]
    for j in range(n):
        ax_, ay_, az_ = anchors[j, 0], anchors[j, 1], anchors[j, 2]
        bent = touching[j]
        bx, by, bz = bend[j, 0], bend[j, 1], bend[j, 2]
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


@njit(cache=True)
def _rotate(rot, kx, ky, kz, angle):
    """hil.runtime.pose.rotate_by(rot, angle * k) in scalars, in place: rot <- S rot re-orthonormalised
    (r <- 1.5 r - 0.5 r r^T r), S = I + sin(angle) K + (1 - cos(angle)) K K the rotation by `angle` about the unit
    axis k (K its cross-product matrix)."""
    s, c = math.sin(angle), 1.0 - math.cos(angle)
    # K K = k k^T - |k|^2 I, written out as numpy's K @ K gives it (the off-diagonal terms one product each).
    step = ((1.0 + c * (-kz * kz - ky * ky), -s * kz + c * (ky * kx), s * ky + c * (kz * kx)),
            (s * kz + c * (kx * ky), 1.0 + c * (-kz * kz - kx * kx), -s * kx + c * (kz * ky)),
            (-s * ky + c * (kx * kz), s * kx + c * (ky * kz), 1.0 + c * (-ky * ky - kx * kx)))
    r2 = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            r2[a, b] = step[a][0] * rot[0, b] + step[a][1] * rot[1, b] + step[a][2] * rot[2, b]
    gram = np.empty((3, 3))                   # r2 r2^T
    for a in range(3):
        for b in range(3):
            gram[a, b] = r2[a, 0] * r2[b, 0] + r2[a, 1] * r2[b, 1] + r2[a, 2] * r2[b, 2]
    for a in range(3):
        for b in range(3):
            rot[a, b] = 1.5 * r2[a, b] - 0.5 * (gram[a, 0] * r2[0, b] + gram[a, 1] * r2[1, b] + gram[a, 2] * r2[2, b])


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
    # I w and I^-1 rhs with I = R I_b R^T, as R (I_b (R^T x)): 3x3 products in scalars (numba's @ calls BLAS,
    # about a microsecond a product at this size).
    lw0, lw1, lw2 = rotated(rot, ib, w[0], w[1], w[2])
    wd0, wd1, wd2 = rotated(rot, ib_inv, mx - (w[1] * lw2 - w[2] * lw1), my - (w[2] * lw0 - w[0] * lw2),
                             mz - (w[0] * lw1 - w[1] * lw0))
    v[0] += h * fx / mass
    v[1] += h * fy / mass
    v[2] += h * fz / mass
    w[0] += h * wd0
    w[1] += h * wd1
    w[2] += h * wd2
    for r in range(3):
        p[r] += h * v[r]
    ox, oy, oz = h * w[0], h * w[1], h * w[2]
    angle = math.sqrt(ox * ox + oy * oy + oz * oz)
    if angle > 1e-14:
        _rotate(rot, ox / angle, oy / angle, oz / angle, angle)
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
def advance_free(n_sub, sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, hand_k, hand_c, h, mass, gravity,
                 comm_weight, hang, ib, ib_inv, eta, eta_back, torque, inertia_w, fc, fv, p, rot, v, w, q, qd,
                 tension, pull, lever, no_hand, zero_m3, zero_m, one_m, touching, x_out, force_out, bend):
    """n_sub substeps (evaluate, then integrate) with no hand on any cable, then the tensions of the state reached:
    the same calls in the same order as hil.plant.physics.Plant.advance makes them one by one, in one dispatch.
    no_hand (m,) all False, zero_m3 (m, 3) and zero_m (m,) zeros, one_m (m,) ones: evaluate's hand arguments;
    touching, x_out, force_out, bend its outputs (scratch)."""
    for _ in range(n_sub):
        evaluate(sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, p, rot, v, w, q, qd,
                 no_hand, zero_m3, zero_m3, zero_m, zero_m, zero_m, one_m, hand_k, hand_c, h, tension, pull, lever,
                 touching, x_out, force_out, bend)
        dx, dy, dz = hang[0] - p[0], hang[1] - p[1], hang[2] - p[2]
        extra = comm_weight * math.sqrt(dx * dx + dy * dy + dz * dz)
        integrate(tension, pull, lever, mass, gravity, extra, ib, ib_inv, eta, eta_back, torque, drum, inertia_w,
                  fc, fv, h, p, rot, v, w, q, qd)
    evaluate(sw, ax, rad, post, anc_b, drum, es, l_ref, damp_t, p, rot, v, w, q, qd,
             no_hand, zero_m3, zero_m3, zero_m, zero_m, zero_m, one_m, hand_k, hand_c, h, tension, pull, lever,
             touching, x_out, force_out, bend)


@njit(cache=True)
def measure_into(q, offsets, counts_per_rad, tension, noise, normal, tension_range, q_out, tau_out):
    """What the sensors read, into q_out and tau_out ((m,) each): encoder angles (rad) quantised to counts_per_rad
    (round half to even, np.rint's rule), tensions (N) with noise * normal added, clipped to [0, tension_range]
    (a NaN stays NaN, as np.clip leaves it)."""
    for i in range(q.shape[0]):
        q_out[i] = np.rint((q[i] + offsets[i]) * counts_per_rad) / counts_per_rad
        t = tension[i] + noise * normal[i]
        tau_out[i] = t if t != t else min(max(t, 0.0), tension_range)
