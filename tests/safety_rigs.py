"""Inputs for the safety functions and machine built from the model (U and W at real poses), where the right answer
is known by construction: shared by the tests of hil.safety."""


import numpy as np

from hil.runtime.model import igem
from hil.runtime.pose import rotation
from hil.safety.machine import CollisionSupervisor, SafetyConfig, SafetyInputs


def pose_geometry(robot, seed=0):
    rng = np.random.default_rng(seed)
    p = np.array([rng.uniform(1.3, 2.3), rng.uniform(1.6, 2.8), rng.uniform(0.8, 1.3)])
    return igem(robot, p, rotation(np.radians(rng.uniform(-4, 4, 3)))), p


def bent(u, rng, angle_deg=20.0):
    """A unit vector `angle_deg` away from u (the collided cable's new direction)."""
    perp = np.cross(u, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    a = np.radians(angle_deg)
    return np.cos(a) * u + np.sin(a) * perp


def consistent_dtau(u, c, u_cr, dtau_c):
    """dtau with U_r dtau = 0 (eq. 13): the others balance the collided cable's change (min norm)."""
    others = [i for i in range(8) if i != c]
    sol, *_ = np.linalg.lstsq(u[others].T, -u_cr * dtau_c, rcond=None)
    dtau = np.zeros(8)
    dtau[others], dtau[c] = sol, dtau_c
    return dtau


def settled(w, stiffness, c, dtau_c):
    """dtau (m,) N of a rig whose cable c carries dtau_c more than desired and whose other cables, drums held, settle
    by their stiffness (N/m): the platform moves by the dx that balances it, W_o K_o W_o^T dx = -w_c dtau_c, and
    the others change by K_o W_o^T dx (platform statics and Hooke, solved whole)."""
    others = [i for i in range(w.shape[1]) if i != c]
    wo, ko = w[:, others], stiffness[others]
    dx = np.linalg.solve((wo * ko) @ wo.T, -w[:, c] * dtau_c)
    dtau = np.zeros(w.shape[1])
    dtau[others], dtau[c] = ko * (wo.T @ dx), dtau_c
    return dtau


RIG_LENGTH = 5.0     # m: the unstretched length the synthetic rigs below give every cable (their stiffness ES / 5 m)


def slack_dtau(geo, robot, c, tau_d_c):
    """Cable c slack (tension 0, dtau_c = -tau_d_c), the platform held by the others (settled): its statics give
    U_{-c} dtau_{-c} = u_c tau_d_c."""
    return settled(geo.w, robot.stiffness / RIG_LENGTH, c, -tau_d_c)


def machine_config(**changes):
    base = dict(threshold=5.0, severe_force=10.0, end_force=5.0, end_hold=1.0, management_duration=5.0,
                release_alpha=1.5, release_speed=0.05, release_max=0.15, recovery_duration=3.0, strategy="auto",
                identifier="composite", identify_window=0.02, identify_delay=0.1, pause=True)
    base.update(changes)
    return SafetyConfig(**base)


def drive(sup, robot, geo, lever, dtau_of_t, ticks):
    """Step the machine at 1 kHz with tau_d = 20 N and tau_m = tau_d + dtau_of_t(t); the actions."""
    tau_d = np.full(8, 20.0)
    actions = []
    for k in range(ticks):
        t = k * 1e-3
        inp = SafetyInputs(t, tau_d + dtau_of_t(t), tau_d, geo.u, geo.w, lever, np.full(8, 5.0), robot.stiffness,
                           robot.drum_radius)
        actions.append(sup.step(inp))
    return actions


def press_response(w, es, length):
    """The tensions' change (N per m) when one cable's path is lengthened with the drums held, column c for cable c:
    K (I - W^T (W K W^T)^-1 W K), K = diag(ES / l); the platform settles where W dtau = 0 (a quasi-static press)."""
    k = np.diag(es / length)
    return k - k @ w.T @ np.linalg.solve(w @ k @ w.T, w @ k)


def locked_drum_rig(robot, ticks: int, extra=lambda t, sup: 0.0, while_locked: bool = False,
                    **config) -> CollisionSupervisor:
    """Cable 6 pressed 8 N from 1 s to 3 s; from then on its locked drum holds it at 5 N however low the bound asks
    (4 N over a bound lowered to tau_min, 1 N), following the desired tension once that is higher, the others
    settled (with `while_locked`, only while its joint loop is scaled to 0: Strategy 1); noise of 0.6 N; extra(t,
    sup) N more on top ((m,) or 0). The machine (machine_config(**config)) after `ticks` ticks at 1 kHz with
    tau_d = 20 N."""
    rng = np.random.default_rng(9)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(**config), robot.tau_min, robot.tau_max, 1000.0)
    tau_d = np.full(8, 20.0)
    for k in range(ticks):
        t = k * 1e-3
        desired = tau_d.copy()
        desired[5] = min(20.0, float(sup.action.tau_max[5]))
        tau_m = desired + rng.normal(0.0, 0.6, 8)
        if 1.0 <= t < 3.0:
            tau_m += hit
        elif t >= 3.0 and (not while_locked or sup.action.gamma_c_scale[5] == 0.0):
            tau_m += settled(geo.w, robot.stiffness / RIG_LENGTH, 5, max(5.0 - desired[5], 0.0))
        tau_m += extra(t, sup)
        sup.step(SafetyInputs(t, tau_m, desired, geo.u, geo.w, lever, np.full(8, RIG_LENGTH), robot.stiffness,
                              robot.drum_radius))
    return sup
