"""The certified 2-D law (ASC2D, distance="corridor") and the toolkit controller set that
drives it in the simulator (issue 19, point 5)."""

import math

import numpy as np
import pytest

import assistme_study as am
from assistme_study.control import (
    ASC,
    ASC2D,
    RangeHold,
    SensorLayout,
    certify_boundary,
    chair_plant,
)
from assistme_study.control.twod import FAN, corridor_distances
from assistme_study.sim.engine import Chair

LAYOUT = SensorLayout()
FP = Chair().footprint()


def _regions(readings, e_r, heading=0.0, n_phi=181, n_rho=300, rho_span=3.0):
    """Brute force: points of every echo region (each valid sensor's cone at ranges from
    ``r - e_r`` out), in the frame of the chair turned in place by ``heading`` (rad, left);
    the echoes stay where they are."""
    a = np.deg2rad(np.asarray(LAYOUT.angles_deg))
    half = math.radians(LAYOUT.beam_deg) / 2
    out = []
    for i, r in enumerate(readings):
        if not (LAYOUT.r_min <= r <= LAYOUT.r_max):
            continue
        rho0 = max(r - e_r, 0.0)
        phi = np.linspace(a[i] - half, a[i] + half, n_phi)[:, None]
        rho = rho0 + np.linspace(0.0, rho_span, n_rho)[None, :]
        x = FP.mount_x + rho * np.cos(phi)
        y = FP.sensor_y[i] + rho * np.sin(phi)
        c, s = math.cos(heading), math.sin(heading)
        out.append((i, (x * c + y * s).ravel(), (-x * s + y * c).ravel()))
    return out


def _brute_corridor(readings, e_r, heading=0.0):
    """Per sensor: least ``x - front`` (at least 0) of the sampled region inside the strip
    ``|y| <= w`` of the turned chair (inf: none in it)."""
    res = np.full(len(readings), np.nan)
    for i, x, y in _regions(readings, e_r, heading):
        inside = np.abs(y) <= FP.half_width
        res[i] = max(x[inside].min() - FP.front, 0.0) if inside.any() else np.inf
    return res


def _random_readings(rng, n):
    r = rng.uniform(0.05, 1.5, size=(n, LAYOUT.n_sensors))
    r[rng.random(r.shape) < 0.15] = np.nan  # some sensors without a valid reading
    return r


def test_corridor_distances_agree_with_sampled_regions():
    # an independent computation: sample each echo region densely and take the nearest point
    # in the corridor; the closed form is a lower bound (never more than what is sampled) and
    # within the sampling's resolution of it
    rng = np.random.default_rng(19)
    reads = _random_readings(rng, 40)
    heads = np.array([0.0, FAN[3], -FAN[7], FAN[20]])
    for e_r in (0.0, 0.02):
        closed = corridor_distances(reads, LAYOUT, FP, e_r, heading=np.tile(heads, (40, 1)))
        for k in range(len(reads)):
            for j, h in enumerate(heads):
                brute = _brute_corridor(reads[k], e_r, h)
                c = closed[k, j]
                np.testing.assert_array_equal(np.isnan(c), np.isnan(brute))
                fin = np.isfinite(brute)
                # a region the samples do not reach into the strip may still graze it (inf
                # sampled, finite closed form) only where the closed form is far ahead
                assert np.all(c[fin] <= brute[fin] + 1e-9)
                assert np.all(brute[fin] - c[fin] <= 0.02)
                graze = np.isinf(brute) & np.isfinite(c)
                assert np.all(c[graze] > 0.3)


def test_a_side_sensors_echo_beside_the_path_does_not_limit_the_speed():
    # the right sensor reads 0.15 m, nothing ahead: the closed form's own example, checked
    # against the geometry: its cone's nearest point in the corridor
    c = corridor_distances([[0.5, 0.5, 0.15]], LAYOUT, FP)[0]
    np.testing.assert_allclose(c, _brute_corridor([0.5, 0.5, 0.15], 0.0), atol=0.01)
    # the left sensor (45 degrees, cone 22.5-67.5) on the front edge 0.25 m left of the axis:
    # a reading beyond 0.075 / sin(22.5 deg) = 0.196 m puts every place its echo can come
    # from beside the footprint's corridor (a box beside the path): no limit; nearer, the
    # cone's inner edge reaches into the corridor
    edge = (FP.half_width - FP.sensor_y[2]) / math.sin(math.radians(22.5))
    for r, free in ((edge + 0.01, True), (edge - 0.01, False)):
        c = corridor_distances([[np.nan, np.nan, r]], LAYOUT, FP)[0]
        assert np.isinf(c[2]) == free == np.isinf(_brute_corridor([np.nan, np.nan, r], 0.0)[2])


def _inside_turned_footprint(x, y, theta):
    """Points (the chair frame at heading 0) inside the footprint turned in place by theta."""
    c, s = np.cos(theta), np.sin(theta)
    xp, yp = x * c + y * s, -x * s + y * c
    return (xp > -FP.rear) & (xp < FP.front) & (np.abs(yp) < FP.half_width)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_turn_at_rest_never_sweeps_the_footprint_into_an_echo_region(sign):
    # at rest with nothing pending, the certified 2-D law lets the chair turn toward a
    # heading only as far as no turned footprint on the way overlaps where an echo can come
    # from; brute force: every region point against the footprint turned every 0.1 degree up
    # to the angle the law allows (turn rate * turn_time), and below the always-allowed creep
    cb = certify_boundary()
    ctrl = ASC2D(ASC(cb), LAYOUT, footprint=FP)
    assert ctrl.distance == "corridor"
    rng = np.random.default_rng(5 if sign > 0 else 6)
    reads = _random_readings(rng, 60)
    reads[:20] = rng.uniform(0.05, 0.4, size=(20, LAYOUT.n_sensors))  # close to something
    # something close on one side only (the turn away from it is free, toward it is not)
    reads[20:40] = rng.uniform(0.8, 2.0, size=(20, LAYOUT.n_sensors))
    reads[20:30, 0] = rng.uniform(0.05, 0.3, size=10)
    reads[30:40, 2] = rng.uniform(0.05, 0.3, size=10)
    n = len(reads)
    w_demand = sign * 1.3
    _, w_r = ctrl.command_many(reads, np.zeros(n), np.full(n, 0.3), np.full(n, w_demand),
                               pending=np.zeros((n, cb.latency_steps, 2)), omega=np.zeros(n))
    w_c = cb.contact_limit / FP.sweep_radius
    t_turn = ctrl.turn_time(cb)
    e_r = cb.bounds.range_error
    allowed_some = 0
    for k in range(n):
        assert np.sign(w_r[k]) == sign and abs(w_r[k]) >= w_c - 1e-12
        # the angle the law found free: rate * turn_time, all 90 degrees of the fan where it
        # passes the demand (1.3 rad/s, more than the fan's rule gives: 90 deg / turn_time)
        gap = min(abs(w_r[k]) * t_turn, math.pi / 2) if abs(w_r[k]) > w_c + 1e-12 else 0.0
        if gap == 0.0:
            continue
        allowed_some += 1
        pts = _regions(reads[k], e_r, n_phi=121, n_rho=200, rho_span=1.0)
        if not pts:
            continue
        x = np.concatenate([p[1] for p in pts])
        y = np.concatenate([p[2] for p in pts])
        near = np.hypot(x, y) <= FP.sweep_radius  # no turned footprint reaches beyond it
        x, y = x[near], y[near]
        theta = np.arange(0.0, gap + 1e-9, math.radians(0.1))[:, None]
        hit = _inside_turned_footprint(x[None, :], y[None, :], sign * theta).any(axis=1)
        assert not hit.any(), (k, theta[hit.argmax(), 0])
    assert allowed_some >= 20  # the rule lets the chair turn near things (no deadlock)
    assert np.sum(np.abs(w_r) == 1.3) >= 10  # and in the open as the driver asks


def test_corridor_law_keeps_the_certificate_for_a_frontal_wall():
    # straight at a wall at full stick, the three front sensors' readings of it (a wall
    # perpendicular to the heading, d ahead of the front edge: each cone's nearest point),
    # the certified 2-D law with its pending commands: no contact above the certified limit
    cb = certify_boundary()
    ctrl = ASC2D(ASC(cb), LAYOUT, footprint=FP)
    plant = chair_plant()
    half = math.radians(LAYOUT.beam_deg) / 2
    hold = RangeHold(3)
    s, v, pending, worst = 2.5, 0.0, 0.0, 0.0
    for _ in range(400):
        reads = hold.update([s / math.cos(max(abs(a) - half, 0.0))
                             for a in np.deg2rad(LAYOUT.angles_deg)])
        u = float(ctrl.command_many(reads[None, :], np.array([v]), np.array([0.536448]),
                                    np.array([0.0]), pending=np.array([[[pending, 0.0]]]),
                                    omega=np.array([0.0]))[0][0])
        s = max(0.0, s - v * plant.dt)
        v, pending = plant.sigma1 * v + plant.sigma2 * min(pending, plant.v_hi), u
        if s == 0.0:
            worst = max(worst, v)
    assert worst <= cb.contact_limit
    assert 0.0 < s < 0.3  # it came close and stopped


class _PendingSpy:
    """A controller that predicts with its pending commands and the turn rate: records what
    the simulator hands it and commands a speed of its own (a ramp), so the pending commands
    can be checked against what it sent."""

    name = "spy"
    pending_steps = 2
    wants_omega = True

    def __init__(self):
        self.calls = []

    def command_many(self, distance, v, v_d, omega_d=0.0, pending=None, omega=None):
        out = 0.01 * (len(self.calls) % 7) + np.zeros(np.shape(v_d))
        self.calls.append((None if pending is None else np.array(pending, dtype=float),
                           None if omega is None else np.array(omega, dtype=float), out.copy()))
        return out, np.asarray(omega_d, dtype=float).copy()


def test_the_simulator_hands_a_law_its_pending_commands_and_turn_rate(tmp_path):
    from tests.sim_fixtures import tiny_circuit

    spy = _PendingSpy()
    res = am.simulate_study(1, seed=2, circuit=tiny_circuit(tmp_path), controllers={"A": spy},
                            distance="nearest", latency_s=0.2, max_time_s=3)
    # latency 0.2 s = 2 periods: at step k the commands of k-2 and k-1 are pending (zeros
    # before the first), oldest first
    sent = [c[2][0] for c in spy.calls]
    for k, (pend, omega, _) in enumerate(spy.calls):
        want = [sent[k - 2] if k >= 2 else 0.0, sent[k - 1] if k >= 1 else 0.0]
        np.testing.assert_array_equal(pend[0], want)
        # the turn rate is the chair's, as logged for that sample
        assert omega[0] == pytest.approx(float(res.logs["omega_radps"].iloc[k]), abs=1e-12)


# ------------------------------------------------------------ the toolkit controller set


@pytest.fixture(scope="module")
def toolkit_set():
    from assistme_study.sim.controllers import controller_set

    return controller_set("toolkit")


def test_the_toolkit_set_drives_the_certified_asc(toolkit_set):
    asc = toolkit_set.controllers["ASC"]
    assert asc.boundary.certified
    # what the simulator runs: the certified 2-D law (corridor distance), RB the parabola
    from assistme_study.sim.study import _setup

    _, _, _, conds, run, name = _setup(
        pool="impaired", circuit="study", rate_hz=10.0, latency_s=0.1, controllers=None,
        controller_set="toolkit", conditions=None, range_sensor=None, speed_sensor=None,
        chair=None, params=None, distance=None, max_time_s=60.0)
    kinds = dict(zip(conds, run, strict=True))
    assert name == "toolkit"
    assert kinds["ASC"].distance == "corridor" and kinds["ASC"].wants_omega
    assert kinds["RB"].distance == "parabola"


def test_the_toolkit_asc_is_still_certified(toolkit_set):
    # the certificate of the 1-D law the toolkit set drives: worst-case contact over every
    # demand sequence within the default limit (0.02 m/s), with the pending commands known
    cert = am.certify(toolkit_set.controllers["ASC"], margins=False, price=False)
    assert cert.safe and cert.worst_contact <= cert.contact_limit == 0.02


def test_the_certified_asc_finishes_the_study_circuit_without_contact():
    # the round-1 deadlock: the chair stopped beside the middle box; now an experienced
    # participant drives the study circuit's four round trips under the toolkit's ASC
    res = am.simulate_study(1, seed=0, pool="experienced", controller_set="toolkit",
                            conditions=["ASC"], max_time_s=600)
    row = res.summary.iloc[0]
    assert bool(row["completed"]) and row["time_s"] < 600
    assert int(row["collisions"]) == 0 and len(res.contacts) == 0
