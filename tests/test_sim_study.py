"""The simulated study: end to end, seeding, the runner's physics and the controllers' use."""

import math

import numpy as np
import pytest
from sim_fixtures import tiny_circuit

import assistme_study as am
from assistme_study.sim.engine import Chair, footprint_overlap, ray_cast

N = 3


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return tiny_circuit(tmp_path_factory.mktemp("circ"))


@pytest.fixture(scope="module")
def result(tiny):
    return am.simulate_study(N, seed=7, circuit=tiny)


@pytest.fixture(scope="module")
def written(result, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "out"
    result.write(out)
    return out


def test_result_shape(result):
    assert result.trials.conditions == ("NA", "RB", "ASC")
    assert len(result.trials) == 3 * N
    assert result.summary["completed"].all()
    assert set(result.pool["participant"]) == {"P001", "P002", "P003"}
    f = result.to_frame()
    assert list(f["participant"].unique()) == ["P001", "P002", "P003"]
    # each participant drives each condition once, in a permutation of 1..3
    for _, g in f.groupby("participant"):
        assert sorted(g["order"]) == [1, 2, 3]
    # the order written in the pool is the order of the trials
    for _, row in result.pool.iterrows():
        g = f[f["participant"] == row["participant"]].sort_values("order")
        assert " ".join(g["condition"]) == row["order"]


def test_trials_and_logs_give_the_same_times_and_collisions(result, written):
    long = am.load_trials(written / "trials.csv")
    logs = am.load_trials(sorted((written / "logs").glob("*.csv")),
                          conditions=long.conditions)
    assert long.formats == ("long",) and set(logs.formats) == {"log"}
    for col in ("time_s", "collisions"):
        a = long.wide(col)
        b = logs.wide(col)
        assert a.equals(b), col
        c = result.trials.wide(col)
        assert np.array_equal(a.to_numpy(), c.to_numpy())
    # and the analysis agrees
    ra, rb = am.analyse(long, alpha=5), am.analyse(logs, alpha=5)
    assert ra["score"].friedman.statistic == rb["score"].friedman.statistic


def test_log_collisions_are_episodes_counted_from_the_samples(result):
    # independent count: runs of contact == 1 in each trial's samples
    for (p, c), g in result.logs.groupby(["participant", "condition"], sort=False):
        contact = g["contact"].to_numpy()
        runs = int(np.sum(np.diff(np.concatenate([[0], contact])) == 1))
        row = result.summary[(result.summary.participant == p)
                             & (result.summary.condition == c)]
        assert runs == int(row["collisions"].iloc[0])
        n_contacts = ((result.contacts.participant == p) & (result.contacts.condition == c)).sum()
        assert n_contacts == runs


def test_same_seed_same_bytes(result, written, tiny, tmp_path):
    again = am.simulate_study(N, seed=7, circuit=tiny)
    out = tmp_path / "again"
    again.write(out)
    files = sorted(p.relative_to(written) for p in written.rglob("*.csv")) + [
        "pool.json"]
    for rel in files:
        assert (written / rel).read_bytes() == (out / rel).read_bytes(), rel
    other = am.simulate_study(1, seed=8, circuit=tiny)
    assert not other.summary["time_s"].equals(again.summary["time_s"].iloc[:3])


def test_participants_do_not_change_when_the_pool_grows(result, tiny):
    small = am.simulate_study(2, seed=7, circuit=tiny)
    big = result
    for col in ("time_s", "collisions", "order", "reduced_share"):
        a = small.summary[col].to_numpy()
        b = big.summary[col].to_numpy()[: a.size]
        assert np.array_equal(a, b), col
    la = small.logs
    lb = big.logs[big.logs["participant"].isin(["P001", "P002"])]
    assert np.array_equal(la.drop(columns=["participant", "condition"]).to_numpy(),
                          lb.drop(columns=["participant", "condition"]).to_numpy())


def test_vectorised_run_equals_per_participant_loop(result, tiny):
    loop = am.simulate_study(N, seed=7, circuit=tiny, vectorise=False)
    assert loop.summary.equals(result.summary)
    assert loop.logs.equals(result.logs)


def test_speed_follows_the_models_first_order_response(result):
    # spec §1 at dt = 0.5: sigma1 = 0.543546, sigma2 = 0.435560; both are affine in dt
    # (sigma1 = 1 + dt*A, sigma2 = dt*B), so at 10 Hz:
    s1 = 1 + 0.1 * (0.543546 - 1) / 0.5
    s2 = 0.1 * 0.435560 / 0.5
    # the profile: the study's chair (1.6 mph forward, 0.32 m/s back; the authors' node) for the
    # default "paper" set of the experienced pool, the model's 1.2 / 0.8 mph otherwise
    paper = result.settings["controller_set"] == "paper"
    v_hi = (1.6 if paper else 1.2) * 0.44704
    v_lo = -0.32 if paper else -0.8 * 0.44704
    lat = 1  # 0.1 s latency at 10 Hz
    for _, g in result.logs.groupby(["participant", "condition"], sort=False):
        v = g["v_mps"].to_numpy()
        vr = g["vr_mps"].to_numpy()
        contact = g["contact"].to_numpy().astype(bool)
        k = np.arange(lat, len(v) - 1)
        free = ~contact[k] & ~contact[k + 1]  # the chair stops at a contact
        pred = s1 * v[k] + s2 * np.clip(vr[k - lat], v_lo, v_hi)
        np.testing.assert_allclose(v[k + 1][free], pred[free], atol=1e-4)  # log: 4 decimals


def test_the_footprint_never_enters_an_obstacle(result):
    lg = result.logs
    ov = footprint_overlap(lg["x_m"].to_numpy(), lg["y_m"].to_numpy(),
                           lg["heading_rad"].to_numpy(), Chair(), result.circuit.rects)
    assert not ov.any()


def test_ray_cast_against_geometry():
    rects = np.array([[1.0, -1.0, 2.0, 1.0]])
    th = np.deg2rad(np.array([0.0, 30.0, -40.0, 60.0, 180.0]))
    d = ray_cast(np.zeros(5), np.zeros(5), np.cos(th), np.sin(th), rects)
    # the face x = 1 at 1/cos(th) while |tan th| <= 1; at 60 deg the ray passes above
    np.testing.assert_allclose(d[:3], 1 / np.cos(th[:3]))
    assert np.isinf(d[3]) and np.isinf(d[4])


def test_footprint_overlap_against_point_sampling():
    rng = np.random.default_rng(0)
    chair = Chair()
    rect = np.array([[0.0, 0.0, 0.5, 0.5]])
    u, w = np.meshgrid(np.linspace(-chair.rear, chair.front, 43),
                       np.linspace(-chair.half_width, chair.half_width, 27))
    u, w = u.ravel(), w.ravel()
    n = 400
    x, y = rng.uniform(-1.2, 1.7, n), rng.uniform(-1.2, 1.7, n)
    th = rng.uniform(-np.pi, np.pi, n)
    got = footprint_overlap(x, y, th, chair, rect)[:, 0]
    agree = 0
    for i in range(n):
        px = x[i] + u * math.cos(th[i]) - w * math.sin(th[i])
        py = y[i] + u * math.sin(th[i]) + w * math.cos(th[i])
        inside = (px > 0) & (px < 0.5) & (py > 0) & (py < 0.5)
        # points sampled 2.5 cm apart: skip poses within a sample step of touching
        near = (px > -0.03) & (px < 0.53) & (py > -0.03) & (py < 0.53)
        if inside.any() or not near.any():
            assert got[i] == inside.any()
            agree += 1
    assert agree > 300


class _Spy:
    """A controller that records how it is called and passes the demand (NA's behaviour)."""

    name = "spy"

    def __init__(self):
        self.shapes = []

    def command_many(self, distance, v, v_d, omega_d=0.0):
        self.shapes.append((np.shape(distance), np.shape(v)))
        return np.asarray(v_d, float).copy(), np.asarray(omega_d, float).copy()


def test_controllers_are_called_through_the_public_protocol(tiny):
    spy = _Spy()
    am.simulate_study(2, seed=1, circuit=tiny, controllers={"A": spy, "NA": am.NA()},
                      distance="nearest", max_time_s=3)
    # one call per control period with the two rows of its condition: nearest distance
    assert spy.shapes[0] == ((2,), (2,)) and len(spy.shapes) == 31
    spy2 = _Spy()
    am.simulate_study(1, seed=1, circuit=tiny, controllers={"A": spy2}, max_time_s=1)
    # "2d": wrapped in ASC2D, which hands the spy the distance to go computed from readings
    assert spy2.shapes[0] == ((1,), (1,))


def test_a_controller_that_stops_the_chair_stops_it(tiny):
    class Stop(_Spy):
        def command_many(self, distance, v, v_d, omega_d=0.0):
            return np.zeros(np.shape(v_d)), np.zeros(np.shape(v_d))

    res = am.simulate_study(1, seed=1, circuit=tiny, controllers={"stop": Stop()},
                            max_time_s=5)
    assert not res.summary["completed"].any()
    assert res.logs["x_m"].eq(res.circuit.start[0]).all()
    assert "did not finish within 5 s" in res.notes[0]


@pytest.mark.parametrize(("kw", "match"), [
    ({"participants": 0}, "participants must be an integer >= 1"),
    ({"seed": -1}, "seed must be an integer >= 0"),
    ({"distance": "3d"}, "distance must be"),
    ({"rate_hz": 0}, r"rate_hz must be in \(0, 1000\] Hz"),
    ({"conditions": ["NA", "XX"]}, "conditions"),
])
def test_bad_parameters(kw, match):
    kw = {"participants": 1, **kw}
    n = kw.pop("participants")
    with pytest.raises(am.ParameterError, match=match):
        am.simulate_study(n, circuit="corridor", **kw)


def test_turn_rate_follows_the_wheels_differential_mode(result):
    # spec §1: the two wheel equations [a b; b a] with damping c and P gain k_p e; the speed is
    # their common mode (time constant (a + b) / (c + k_p e) = 1.095 s), the turn rate their
    # differential mode ((a - b) / (c + k_p e)), written out here from the spec's parameters
    m_w, r, l_w, m_b = 2.6, 13 * 0.0254 / 2, 0.55, 200.0
    i_w, i_zz = 0.5 * m_w * r**2, m_b / 12 * (0.45**2 + 0.25**2)
    j_m = 8.31e-5 + 1.3e-5
    b_m = 1.106646108604682e-04 + 7.383476741376615e-05
    a = (m_w + m_b / 4 + i_zz / l_w**2) * r**2 + i_w + 0.97 * j_m * 26**2
    b = (m_b / 4) * r**2 - i_zz * (r / l_w) ** 2
    damp = 0.97 * b_m * 26**2 + 0.1 * 0.97 * 26
    assert (a + b) / damp == pytest.approx(1.0954, abs=1e-4)
    tau = (a - b) / damp
    assert am.sim.engine.yaw_time_constant() == pytest.approx(tau, rel=1e-12)
    k_a = math.exp(-0.1 / tau)
    w_max = 1.0 if result.settings["controller_set"] == "paper" else 2 * 0.8 * 0.44704 / 0.55
    for _, g in result.logs.groupby(["participant", "condition"], sort=False):
        w = g["omega_radps"].to_numpy()
        wr = g["omegar_radps"].to_numpy()
        contact = g["contact"].to_numpy().astype(bool)
        k = np.arange(1, len(w) - 1)
        free = ~contact[k] & ~contact[k + 1]
        pred = k_a * w[k] + (1 - k_a) * np.clip(wr[k - 1], -w_max, w_max)
        np.testing.assert_allclose(w[k + 1][free], pred[free], atol=1e-4)


def test_after_a_contact_the_driver_backs_off_clear_of_it(tmp_path):
    from assistme_study.sim.engine import RECOVER_M, RECOVER_MAX_S

    clear_m = 0.1  # the documented rule: the episode ends 0.1 m clear of the obstacle

    tiny = tiny_circuit(tmp_path)
    bold = tmp_path / "bold.toml"  # no own slowing, a wobbly hand: contacts on the tiny circuit
    bold.write_text(
        'name = "bold"\n[traits]\nv_pref = 0.7\nturn_speed = 0.8\nlookahead_m = 0.9\n'
        'caution = 0.0\nsteer_noise = 0.4\nspeed_noise = 0.05\nnoise_tau_s = 1.0\n'
        'reaction_s = 0.3\nlapse_per_min = 0.0\nlapse_s = 1.0\ndwell_s = 1.0\n'
        '[[kind]]\nname = "naughty"\n', encoding="utf-8")
    res = am.simulate_study(4, seed=3, circuit=tiny, pool=bold, conditions=["NA"],
                            max_time_s=120.0)
    grown = Chair(rear=0.30 + clear_m, front=0.75 + clear_m, half_width=0.325 + clear_m)
    rect = dict(zip(res.circuit.rect_names, res.circuit.rects, strict=True))
    episodes = 0
    for (p, c), g in res.logs.groupby(["participant", "condition"], sort=False):
        contact = g["contact"].to_numpy()
        pose = g[["x_m", "y_m", "heading_rad"]].to_numpy()
        hits = res.contacts[(res.contacts.participant == p) & (res.contacts.condition == c)]
        starts = np.flatnonzero(np.diff(np.concatenate([[0], contact])) == 1)
        ends = np.flatnonzero(np.diff(np.concatenate([contact, [0]])) == -1)
        assert len(starts) == len(hits)
        for s_, e, obstacle in zip(starts, ends, hits["obstacle"], strict=True):
            if e + 1 >= len(contact):
                continue  # the trial ended during the episode
            episodes += 1
            # the driver reversed RECOVER_M from where it touched (or for RECOVER_MAX_S) ...
            moved = np.hypot(*(pose[s_:e + 2, :2] - pose[s_, :2]).T).max()
            assert moved >= RECOVER_M - 1e-3 or (e + 1 - s_) * 0.1 >= RECOVER_MAX_S - 0.15
            # ... and the episode ends only once the chair is 0.1 m clear of that obstacle
            x, y, th = pose[e + 1]
            assert not footprint_overlap(np.array([x]), np.array([y]), np.array([th]), grown,
                                         rect[obstacle][None, :]).any()
    assert episodes >= 3


def test_without_logs_the_outcomes_are_the_same_and_nothing_is_written(result, tiny, tmp_path):
    lean = am.simulate_study(N, seed=7, circuit=tiny, logs=False)
    assert lean.summary.equals(result.summary)
    # the contacts' kinds need the poses before each contact, which logs=False does not keep
    assert lean.contacts.drop(columns="kind").equals(result.contacts.drop(columns="kind"))
    assert (lean.contacts["kind"] == "not classified (logs=False)").all()
    assert len(lean.logs) == 0 and list(lean.logs.columns) == list(result.logs.columns)
    with pytest.raises(am.ParameterError, match="logs=False"):
        lean.write(tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_trials_stopped_at_the_cap_are_unfinished_everywhere(tiny, tmp_path):
    res = am.simulate_study(2, seed=7, circuit=tiny, max_time_s=8.0)  # too short to finish
    assert not res.summary["completed"].any()
    assert (res.summary["time_s"] == 8.0).all()
    res.write(tmp_path / "out")
    import pandas as pd

    written = pd.read_csv(tmp_path / "out" / "trials.csv")
    assert (written["completed"] == 0).all() and len(written) == 6
    assert res.notes[-1].startswith("6 trial(s) did not finish within 8 s")
    assert "P001/NA" in res.notes[-1] and "P002/ASC" in res.notes[-1]
    # and a trial that ends in time is completed
    assert am.simulate_study(1, seed=7, circuit=tiny).summary["completed"].all()
