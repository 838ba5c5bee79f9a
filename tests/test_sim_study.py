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
