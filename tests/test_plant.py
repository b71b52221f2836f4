"""The emulated plant: energy balance of the integrator, the hand against a hand
computation, the non-backdrivable winch, unilateral cables."""

import numpy as np
import pytest
from scipy.optimize import brentq

from hil.config import DEFAULT_CONFIG, load_config
from hil.plant.physics import Plant, auto_direction
from hil.runtime.model import igem
from hil.scenario import Collision, Scenario
from tests.safety_rigs import press_response

CONSERVATIVE = {
    "winch": {"friction_coulomb": 0.0, "friction_viscous": 0.0},
    "plant": {"cable_damping": 0.0, "non_backdrivable": False, "gear_efficiency": 1.0,
              "comm_cable": {"mass_per_length": 0.0}},
}


def plant_with(overrides=None, collisions=(), seed=0):
    cfg = load_config(DEFAULT_CONFIG, overrides)
    return Plant(cfg, Scenario(name="t", seed=seed, duration=10.0, collisions=list(collisions)))


def total_energy(plant, torque):
    # The constant motor torque is a conservative load: its potential is -Gamma . q.
    return plant.energy() - float(torque @ plant.state.q)


@pytest.mark.parametrize("substeps", [2, 4])
def test_energy_is_conserved_without_dissipation(substeps):
    plant = plant_with({**CONSERVATIVE, "plant": {**CONSERVATIVE["plant"], "substeps": substeps}})
    torque = plant.robot.drum_radius * plant.truth.tension        # holds the equilibrium
    plant.state.velocity[:] = [0.05, -0.03, 0.02]
    plant.state.omega[:] = [0.05, 0.0, -0.04]
    plant._tension(plant.state)
    e0 = total_energy(plant, torque)
    kinetic0 = 0.5 * plant.robot.mass * 0.05**2
    drift = []
    for _ in range(2000):
        plant.advance(torque)
        drift.append(total_energy(plant, torque) - e0)
    drift = np.abs(drift)
    assert drift.max() < 0.03 * kinetic0, drift.max() / kinetic0
    # The motion is real: the platform oscillated (elastic and kinetic energy exchanged).
    assert np.linalg.norm(plant.state.velocity) > 1e-3


def test_damping_and_friction_only_dissipate():
    plant = plant_with({"plant": {"comm_cable": {"mass_per_length": 0.0}}})
    torque = plant.robot.drum_radius * plant.truth.tension
    plant.state.velocity[:] = [0.05, -0.03, 0.02]
    plant._tension(plant.state)
    energies = []
    for _ in range(1000):
        plant.advance(torque)
        energies.append(plant.energy() - float(torque @ plant.state.q))
    energies = np.array(energies)
    assert energies[-1] < energies[0] and np.all(np.diff(energies) < 1e-6)


def test_at_rest_the_homed_plant_is_in_equilibrium():
    plant = plant_with()
    torque = plant.robot.drum_radius * plant.truth.tension
    p0 = plant.state.position.copy()
    for _ in range(500):
        plant.advance(torque)
    assert np.linalg.norm(plant.state.position - p0) < 1e-4


def test_non_backdrivable_winch_is_not_turned_by_tension():
    plant = plant_with()
    q0 = plant.state.q.copy()
    for _ in range(300):
        plant.advance(np.zeros(8))            # no motor torque: tension alone pulls on the drums
    assert np.abs(plant.state.q - q0).max() == 0.0
    free = plant_with({"plant": {"non_backdrivable": False}})
    for _ in range(300):
        free.advance(np.zeros(8))
    assert np.all(free.state.q < q0 - 1e-3)   # backdrivable: the cables unwind the drums


def test_only_motor_torque_pays_out_a_non_backdrivable_winch():
    plant = plant_with()
    q0 = plant.state.q.copy()
    torque = plant.robot.drum_radius * plant.truth.tension
    torque[2] = -0.5                          # drive drum 3 backwards
    for _ in range(200):
        plant.advance(torque)
    assert plant.state.q[2] < q0[2] - 1e-3


def test_a_slack_cable_pulls_nothing():
    plant = plant_with()
    plant.state.q[4] -= 0.05 / plant.robot.drum_radius[4]      # pay out 5 cm of cable 5
    plant._tension(plant.state)
    assert plant.truth.tension[4] == 0.0
    assert np.all(plant.truth.tension[np.arange(8) != 4] > 0)


def test_hand_contact_force_against_a_hand_computation():
    """Point pulleys, platform held: the hand pushes cable 3 across at 40% of its length.
    Balance k (delta - x) = tau(x) (x / a1 + x / a2) with the bent length solved by brentq."""
    depth, frac, cable = 0.12, 0.4, 3
    col = Collision(cable=cable, start=0.0, position=frac, depth=depth, ramp=0.1, hold=5.0, release=0.1)
    # Static case: no hand damping (with damping the contact point only creeps there).
    plant = plant_with({"pulleys": {"radius": 0.0}, "plant": {"hand": {"stiffness": 1500.0, "damping": 0.0}}}, [col])
    s = plant.state
    s.t = 1.0                                  # in the hold phase
    plant._tension(s)
    contact = plant.contacts[0]
    rob, i = plant.robot, cable - 1
    a = rob.swivel_points[i]
    b = s.position + s.rot @ rob.anchors[i]
    length = np.linalg.norm(b - a)
    d = auto_direction((b - a) / length)
    assert np.allclose(contact.direction, d)
    l_u = rob.l_ref[i] - rob.drum_radius[i] * s.q[i]
    k = plant.hand_k
    l1, l2 = frac * length, (1 - frac) * length

    def balance(x):
        a1, a2 = np.hypot(l1, x), np.hypot(l2, x)
        tau = rob.stiffness[i] * (rob.post_length[i] + a1 + a2 - l_u) / l_u
        return k * (depth - x) - tau * (x / a1 + x / a2)

    x = brentq(balance, 0.0, depth, xtol=1e-12)
    assert abs(contact.x - x) < 1e-6
    assert abs(contact.force - k * (depth - x)) < 1e-3
    assert plant.truth.contact_force == contact.force > 1.0
    # The bent cable pulls the platform toward the contact point, not the pulley.
    bend = contact.origin + contact.x * contact.direction
    tension = rob.stiffness[i] * (rob.post_length[i] + np.linalg.norm(bend - a) + np.linalg.norm(b - bend) - l_u) / l_u
    assert abs(plant.truth.tension[i] - tension) < 1e-6


def test_measurements_are_quantised_and_noisy():
    plant = plant_with(seed=5)
    q, _tau = plant.measure()
    step = 2 * np.pi / plant.cfg.plant.encoder_counts_per_rev
    assert np.allclose(np.round(q / step) * step, q) and np.abs(q - plant.state.q).max() <= step / 2 + 1e-12
    errs = np.array([plant.measure()[1] - plant.truth.tension for _ in range(2000)])
    assert abs(errs.std() - plant.cfg.plant.tension_noise) < 0.05
    other = plant_with(seed=6)
    assert not np.allclose(other.measure()[1], plant_with(seed=5).measure()[1])


def test_the_compiled_measurement_is_numpy_s_to_the_bit():
    """Same state, same noise stream: kernel.measure_into against round / clip in numpy, with angles on a count's
    half (round half to even), tensions pushed under 0 and over the range, and encoder offsets."""
    a, b = plant_with(seed=9), plant_with(seed=9)
    rng = np.random.default_rng(1)
    step = 2 * np.pi / a.cfg.plant.encoder_counts_per_rev
    for k in range(300):
        q = rng.uniform(-50, 50, 8)
        q[: k % 4] = (np.round(q[: k % 4] / step) + 0.5) * step          # exactly halfway between two counts
        tension = rng.uniform(-5, a.tension_range + 5, 8)
        offsets = rng.uniform(-1, 1, 8) * (k % 2)
        for p in (a, b):
            p.state.q, p.truth.tension, p.encoder_offsets = q.copy(), tension.copy(), offsets.copy()
        (qa, ta), (qb, tb) = a.measure(), b.measure_reference()
        assert np.array_equal(qa, qb) and np.array_equal(ta, tb)


def test_a_push_turned_about_the_cable_stays_across_it():
    """pushed_direction: unit, perpendicular to the cable at every angle; 0 is auto's horizontal push, 180 its
    opposite, +90 has the larger height and -90 the mirror of it; a turn by a then by b is a turn by a + b."""
    from hil.plant.physics import auto_direction, pushed_direction

    rng = np.random.default_rng(4)
    for _ in range(50):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        for a in (-180, -135, -90, -45, 0, 30, 90, 135, 180):
            d = pushed_direction(u, a)
            assert np.linalg.norm(d) == pytest.approx(1.0) and abs(d @ u) < 1e-12
        np.testing.assert_allclose(pushed_direction(u, 0.0), auto_direction(u), atol=1e-12)
        np.testing.assert_allclose(pushed_direction(u, 180.0), -auto_direction(u), atol=1e-12)
        up, down = pushed_direction(u, 90.0), pushed_direction(u, -90.0)
        np.testing.assert_allclose(up, -down, atol=1e-12)
        assert up[2] >= 0.0 and abs(up @ auto_direction(u)) < 1e-12
        c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
        np.testing.assert_allclose(pushed_direction(u, 40.0), c * auto_direction(u) + s * up, atol=1e-12)


def test_around_is_for_the_auto_direction_only():
    from hil.scenario import Collision

    with pytest.raises(ValueError, match="around turns the auto direction"):
        Collision(cable=1, start=1.0, position=0.5, depth=0.1, ramp=0.3, hold=1.0, release=0.3,
                  direction=[1.0, 0.0, 0.0], around=45.0)
    with pytest.raises(ValueError):
        Collision(cable=1, start=1.0, position=0.5, depth=0.1, ramp=0.3, hold=1.0, release=0.3, around=270.0)


def test_an_upward_press_lifts_the_contact_point(cfg):
    """A press at +90 deg moves the cable's contact point up in the plant, one at -90 down, one at 0 sideways: the
    truth of where the bent cable meets the hand (an independent check that the hand pushed the way `around` says)."""
    from hil.plant.physics import Plant
    from hil.scenario import Collision, Scenario

    rise = {}
    for around in (90.0, -90.0, 0.0):
        col = Collision(cable=3, start=0.05, position=0.5, depth=0.08, ramp=0.2, hold=0.5, release=0.2, around=around)
        plant = Plant(cfg, Scenario(name="up", seed=1, duration=1.0, collisions=[col]))
        z = []
        for _ in range(400):
            plant.advance(np.zeros(8))
            if plant.truth.contact_cable == 3:
                z.append(plant.truth.contact_point[2])
        assert z, around
        rise[around] = max(z, key=lambda v: abs(v - z[0])) - z[0]
    assert rise[90.0] > 0.01 and rise[-90.0] < -0.01 and abs(rise[0.0]) < 1e-3, rise     # 0: across, level


def test_the_platform_s_rotation_step_is_rodrigues_formula_reorthonormalised():
    """kernel._rotate against pose.rotate_by (the numpy Rodrigues step, re-orthonormalised), and against scipy's
    rotation vector as a second opinion; the result stays a rotation."""
    from scipy.spatial.transform import Rotation

    from hil.plant import kernel
    from hil.runtime.pose import rotate_by
    rng = np.random.default_rng(3)
    for _ in range(300):
        rot = Rotation.random(random_state=rng).as_matrix()
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        angle = float(rng.uniform(1e-9, 0.05))
        got = rot.copy()
        kernel._rotate(got, *k, angle)
        assert np.allclose(got, rotate_by(rot, angle * k), rtol=0, atol=1e-15)
        assert np.allclose(got, Rotation.from_rotvec(angle * k).as_matrix() @ rot, rtol=0, atol=1e-14)
        assert np.allclose(got @ got.T, np.eye(3), atol=1e-14) and np.linalg.det(got) > 0


def test_a_tick_without_a_hand_in_one_compiled_call_is_the_substep_by_substep_tick(cfg):
    """Plant.advance with no hand runs its substeps in one compiled call (kernel.advance_free); the same torques
    through the substeps one by one (the path a tick with a hand takes) reach the same state, bit for bit."""
    sc = Scenario(name="free", seed=3, duration=3.0)
    fast, slow = Plant(cfg, sc), Plant(cfg, sc)
    rng = np.random.default_rng(4)
    for _ in range(1500):
        torque = 1.0 + 0.5 * rng.standard_normal(8)
        fast.advance(torque)
        slow.torque = np.asarray(torque, float)
        for _ in range(slow.substeps):
            slow._substep(slow.state)
        slow.state.t = round(slow.state.t / slow.dt) * slow.dt
        slow._tension(slow.state)
    for name in ("position", "rot", "velocity", "omega", "q", "qd"):
        assert np.array_equal(getattr(fast.state, name), getattr(slow.state, name)), name
    assert fast.state.t == slow.state.t and np.array_equal(fast.truth.tension, slow.truth.tension)
    assert np.ptp(fast.state.q) > 0.1                  # the drums did turn: not a comparison of two rests


def test_a_drum_paid_out_with_the_drums_held_settles_where_the_press_response_says(cfg):
    """The plant against the quasi-static stiffness model (independent: K - K W^T (W K W^T)^-1 W K, the platform
    rebalanced): 3 mm paid out on one drum, every drum else held by its non-backdrivable gear (zero torque), moves
    the eight tensions as the press response's column predicts; tools/studies/probe_study.py reads the twins'
    answers to such a probe."""
    plant = Plant(cfg, Scenario(name="pay", seed=0, duration=3.0))
    zero = np.zeros(8)
    for _ in range(200):
        plant.advance(zero)
    before = plant.truth.tension.copy()
    geo = igem(plant.robot, plant.state.position, plant.state.rot)
    predicted = press_response(geo.w, plant.robot.stiffness, geo.length)[:, 2] * -0.003
    plant.state.q[2] -= 0.003 / plant.robot.drum_radius[2]
    for _ in range(1500):
        plant.advance(zero)
    change = plant.truth.tension - before
    assert change[2] < -2.0                                    # the paid-out cable lost tension: a real step
    assert np.abs(change - predicted).max() < 0.04 * np.abs(predicted).max(), (change, predicted)


@pytest.mark.parametrize("cable", [2, 5])
def test_a_hand_s_bend_is_read_from_the_encoders_and_tensions_as_the_plant_bends_the_cable(cfg, cable):
    """safety.closure.path_excess against the plant's own geometry (independent: the two straight segments through
    the hand's contact point, over the straight line from the pulley exit to the anchor): a hand on a cable, the
    drums held, the platform pushed off its pose by the press; the encoders and the noisy tensions, windowed over
    20 ms as the pipeline does, read the bend (8.8 mm) within 0.3 mm, and nothing before the hand came."""
    from hil.runtime.model import pulley_exit
    from hil.safety.closure import length_residual, path_excess

    col = Collision(cable=cable + 1, start=0.3, position=0.45, depth=0.12, ramp=0.3, hold=5.0, release=0.3)
    plant = Plant(cfg, Scenario(name="bend", seed=2, duration=5.0, collisions=[col]))
    rob, zero = plant.robot, np.zeros(8)
    start = plant.state.position.copy()
    geo0 = igem(rob, start, plant.state.rot.copy())     # the desired pose: where it started

    def windowed_residual() -> np.ndarray:
        taus = []
        for _ in range(20):
            plant.advance(zero)
            taus.append(plant.measure()[1])
        q = plant.measure()[0]
        return length_residual(rob.l_ref - rob.drum_radius * q, np.mean(taus, axis=0), rob.stiffness, geo0.length)

    e0 = windowed_residual()
    for _ in range(900):
        plant.advance(zero)
    e = windowed_residual()
    anchor = plant.state.position + plant.state.rot @ rob.anchors[cable]
    exit_pt, _, free, _ = pulley_exit(rob.swivel_points[cable:cable + 1], rob.swivel_axes[cable:cable + 1],
                                      rob.pulley_radius[cable:cable + 1], anchor[None])
    c = plant.truth.contact_point
    bend = np.linalg.norm(c - exit_pt[0]) + np.linalg.norm(anchor - c) - free[0]
    assert plant.truth.contact_force > 3.0 and bend > 3e-3                    # a real press and a real bend
    assert np.linalg.norm(plant.state.position - start) > 2e-4               # the pose error the residual leaves out
    taut = np.ones(8, bool)
    assert path_excess(geo0.w, e, e0, taut, cable) == pytest.approx(bend, abs=3e-4)
    assert abs(path_excess(geo0.w, e0, e0, taut, cable)) < 1e-12


def test_two_hands_at_once_each_bend_their_own_cable_as_alone_and_their_pulls_add():
    """Two people: hands on cables 3 and 6 at the same time, the platform held. Each cable's contact, tension and
    pull are what that hand alone makes of it (each bend depends only on its own cable), so the platform's net
    force is the single-hand cases' combined; the truth has one force per cable and names the stronger hand."""
    hand = {"pulleys": {"radius": 0.0}, "plant": {"hand": {"stiffness": 1500.0, "damping": 0.0}}}
    a = Collision(cable=3, start=0.0, position=0.4, depth=0.12, ramp=0.1, hold=5.0, release=0.1)
    b = Collision(cable=6, start=0.2, position=0.7, depth=0.06, ramp=0.1, hold=5.0, release=0.1, direction=[0, 0, 1])

    def held(collisions):
        plant = plant_with(hand, collisions)
        plant.state.t = 1.0
        plant._tension(plant.state)
        return plant

    both, only_a, only_b, none = held([a, b]), held([a]), held([b]), held([])
    for i, alone in ((2, only_a), (5, only_b)):
        assert both.truth.contact_forces[i] == alone.truth.contact_forces[i] > 1.0
        assert both.truth.tension[i] == alone.truth.tension[i] != none.truth.tension[i]
        np.testing.assert_array_equal(both._pull[i], alone._pull[i])
    assert np.count_nonzero(np.isfinite(both.truth.contact_forces)) == 2
    force = lambda p: (p.truth.tension[:, None] * p._pull).sum(axis=0)       # noqa: E731
    np.testing.assert_allclose(force(both) - force(none), (force(only_a) - force(none)) + (force(only_b) - force(none)),
                               atol=1e-9)
    strong = 3 if both.truth.contact_forces[2] > both.truth.contact_forces[5] else 6
    assert both.truth.contact_cable == strong and both.truth.contact_force == np.nanmax(both.truth.contact_forces)
    both.state.t = 9.0                      # both hands gone
    both._tension(both.state)
    assert np.isnan(both.truth.contact_forces).all() and both.truth.contact_cable == 0
