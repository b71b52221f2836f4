"""The IGEM compiled with numba (the supervisor's hot path): hil.runtime.model.igem_reference as scalar loops.

`pulley1` is one cable's pulley exit; `igem_into` fills the Geometry arrays of every cable in place.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def pulley1(d, z, r, tx, ty, tz):
    """One cable of hil.model.pulley_exit: exit point, unit vector to the target, free and arc lengths."""
    vx, vy, vz = tx - d[0], ty - d[1], tz - d[2]
    vz_ = vx * z[0] + vy * z[1] + vz * z[2]
    xx, xy, xz = vx - vz_ * z[0], vy - vz_ * z[1], vz - vz_ * z[2]
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / n, xy / n, xz / n
    cx, cy, cz = d[0] + r * xx, d[1] + r * xy, d[2] + r * xz
    ctx, cty, ctz = tx - cx, ty - cy, tz - cz
    a = ctx * xx + cty * xy + ctz * xz
    h = ctx * z[0] + cty * z[1] + ctz * z[2]
    dd = math.sqrt(a * a + h * h)
    free = math.sqrt(max(dd * dd - r * r, 0.0))
    ratio = min(max(r / dd, -1.0), 1.0)
    theta = math.atan2(h, a) + math.acos(ratio)
    ct, st = math.cos(theta), math.sin(theta)
    ex, ey, ez = cx + r * (ct * xx + st * z[0]), cy + r * (ct * xy + st * z[1]), cz + r * (ct * xz + st * z[2])
    return ex, ey, ez, (tx - ex) / free, (ty - ey) / free, (tz - ez) / free, free, r * (math.pi - theta)


@njit(cache=True)
def igem_into(sw, ax, rad, post, anc_b, p, rot, anchors, exits, u, free, length, w):
    """hil.runtime.model.igem for all cables, written into the given arrays (the supervisor's hot path)."""
    for j in range(anc_b.shape[0]):
        lx = rot[0, 0] * anc_b[j, 0] + rot[0, 1] * anc_b[j, 1] + rot[0, 2] * anc_b[j, 2]
        ly = rot[1, 0] * anc_b[j, 0] + rot[1, 1] * anc_b[j, 1] + rot[1, 2] * anc_b[j, 2]
        lz = rot[2, 0] * anc_b[j, 0] + rot[2, 1] * anc_b[j, 1] + rot[2, 2] * anc_b[j, 2]
        bx, by, bz = p[0] + lx, p[1] + ly, p[2] + lz
        ex, ey, ez, ux, uy, uz, fr, arc = pulley1(sw[j], ax[j], rad[j], bx, by, bz)
        anchors[j, 0], anchors[j, 1], anchors[j, 2] = bx, by, bz
        exits[j, 0], exits[j, 1], exits[j, 2] = ex, ey, ez
        u[j, 0], u[j, 1], u[j, 2] = ux, uy, uz
        free[j] = fr
        length[j] = post[j] + arc + fr
        w[0, j], w[1, j], w[2, j] = ux, uy, uz
        w[3, j] = ly * uz - lz * uy
        w[4, j] = lz * ux - lx * uz
        w[5, j] = lx * uy - ly * ux
