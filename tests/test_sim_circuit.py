"""Circuit and pool files: shipped ones load, bad ones give one line naming file, key, line."""

import json

import numpy as np
import pytest
from sim_fixtures import TINY

import assistme_study as am
from assistme_study.errors import DataError
from assistme_study.sim import load_circuit, load_pool
from assistme_study.sim.engine import Chair, footprint_overlap
from assistme_study.sim.pool import TRAITS, draw_participant


@pytest.mark.parametrize("name", ["study", "corridor"])
def test_shipped_circuits_are_drivable(name):
    c = load_circuit(name)
    pts, kind = c.route()
    # the route ends at home after `round_trips` picks and places
    assert (kind == 1).sum() == c.round_trips and (kind == 2).sum() == c.round_trips
    assert kind[-1] == 2
    # the chair fits at the start and can turn on the spot at both stops without touching
    x0, y0, h0 = c.start
    assert not footprint_overlap(np.array([x0]), np.array([y0]), np.array([h0]), Chair(),
                                 c.rects).any()
    th = np.linspace(-np.pi, np.pi, 73)
    for x, y in [c.outbound[-1], c.inbound[-1]]:
        ov = footprint_overlap(np.full(th.size, x), np.full(th.size, y), th, Chair(), c.rects)
        assert not ov.any(), (name, x, y)


def test_study_circuit_lanes_are_in_the_usual_range():
    # the issue: lanes of about 1.5-2.5 m; box -> wall beside the middle box, and the gate
    c = load_circuit("study")
    rects = dict(c.obstacles)
    mid = rects["middle_box"]
    assert 1.5 <= mid[1] <= 2.5 and 1.5 <= c.size[1] - mid[3] <= 2.5
    gate = rects["gate_high"][1] - rects["gate_low"][3]
    assert 1.5 <= gate <= 2.5


def _write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize(("old", "new", "match"), [
    ('rect = [2.0, 0.0, 2.4, 0.7]', 'rect = [2.4, 0.0, 2.0, 0.7]',
     r"c\.toml:10: key 'obstacle\[0\]\.rect': expected x0 < x1"),
    ('rect = [4.0, 1.0, 4.3, 1.4]', 'rect = [4.0, 1.0, 4.9, 1.4]',
     r"c\.toml:13: key 'obstacle\[1\]\.rect': rectangle .* is not inside the arena"),
    ('round_trips = 1', 'round_trips = 0', r"c\.toml:3: key 'round_trips': expected an integer"),
    ('size = [4.6, 2.4]', 'size = [4.6]', r"c\.toml:5: key 'arena\.size': expected a list of 2"),
    ('[1.6, 1.35], [2.4, 1.45]', '[1.6, 1.35], [2.2, 0.5]',
     r"key 'route\.outbound': waypoint \[2\.2, 0\.5\] lies inside obstacle 'box'"),
    ('name = "tiny"', 'name = "tiny"\ncolour = "red"', r"c\.toml:3: key 'colour': unknown key"),
    ('size = [4.6, 2.4]', 'size = [4.6, 2.4', r"c\.toml:6: invalid TOML"),
])
def test_bad_circuit_file(tmp_path, old, new, match):
    assert old in TINY
    p = _write(tmp_path, TINY.replace(old, new))
    with pytest.raises(DataError, match=match):
        load_circuit(p)


def test_json_circuit_and_its_errors(tmp_path):
    import tomllib

    doc = tomllib.loads(TINY)
    p = _write(tmp_path, json.dumps(doc, indent=1), "c.json")
    assert load_circuit(p).name == "tiny"
    p.write_text('{\n "name": "x",\n "arena": {"size": [1, 2]\n}', encoding="utf-8")
    with pytest.raises(DataError, match=r"c\.json:4: invalid JSON"):
        load_circuit(p)
    doc["start"]["pose"] = [9.0, 1.0, 0.0]
    p.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(DataError, match=r"c\.json: key 'start\.pose': start .* outside"):
        load_circuit(p)


def test_missing_circuit_names_the_shipped_ones():
    with pytest.raises(DataError, match="shipped circuits: study, corridor"):
        load_circuit("nowhere.toml")


def test_shipped_pools_and_their_draws():
    for name in ("experienced", "impaired"):
        pool = load_pool(name)
        g = np.random.default_rng(0)
        draws = [draw_participant(pool, g) for _ in range(300)]
        for t in TRAITS:
            v = np.array([d[t] for d in draws])
            assert np.all(np.isfinite(v))
        kinds = {d["kind"] for d in draws}
        assert kinds == {k[0] for k in pool.kinds}
    # the impaired pool reacts later and wobbles more than the experienced one
    g = np.random.default_rng(1)
    e = [draw_participant(load_pool("experienced"), g) for _ in range(200)]
    i = [draw_participant(load_pool("impaired"), g) for _ in range(200)]
    assert np.mean([d["reaction_s"] for d in i]) > 1.5 * np.mean([d["reaction_s"] for d in e])
    # (the calibrated experienced pool's steering noise median is 0.081, impaired's 0.15)
    assert np.median([d["steer_noise"] for d in i]) > 1.5 * np.median([d["steer_noise"]
                                                                         for d in e])


def test_pool_distribution_moments():
    # uniform(0.2, 0.35) and a clipped normal: moments from the definitions, not the code
    pool = load_pool("experienced")
    g = np.random.default_rng(3)
    d = [draw_participant(pool, g) for _ in range(4000)]
    r = np.array([x["reaction_s"] for x in d])
    assert r.min() >= 0.2 and r.max() <= 0.35
    assert abs(r.mean() - 0.275) < 0.003
    # v_pref ~ N(mu, sd) clipped to [a, b], the values read from the pool file itself:
    # E[clip(X, a, b)] = a Phi(al) + b (1 - Phi(be)) + mu (Phi(be) - Phi(al))
    # - sd (phi(be) - phi(al)), al = (a - mu) / sd, be = (b - mu) / sd
    import tomllib
    from importlib import resources

    from scipy.stats import norm

    doc = tomllib.loads(resources.files("assistme_study.sim").joinpath(
        "data", "experienced.toml").read_text(encoding="utf-8"))
    vp = doc["kind"][0]["v_pref"]
    mu, sd, a, b = vp["mean"], vp["sd"], vp["low"], vp["high"]
    al, be = (a - mu) / sd, (b - mu) / sd
    expect = (a * norm.cdf(al) + b * norm.sf(be) + mu * (norm.cdf(be) - norm.cdf(al))
              - sd * (norm.pdf(be) - norm.pdf(al)))
    v = np.array([x["v_pref"] for x in d])
    assert abs(v.mean() - expect) < 4 * sd / np.sqrt(len(v))
    assert v.max() <= b and v.min() >= a
    assert abs((v == b).mean() - norm.sf(be)) < 0.02


POOL = """
name = "p"
[traits]
v_pref = 0.4
turn_speed = 0.8
lookahead_m = 0.8
caution = 1.0
steer_noise = {dist = "lognormal", median = 0.05, sigma = 0.3}
speed_noise = 0.02
noise_tau_s = 1.0
reaction_s = 0.3
lapse_per_min = 0.0
lapse_s = 1.0
dwell_s = 2.0
[[kind]]
name = "expert"
"""


@pytest.mark.parametrize(("old", "new", "match"), [
    ("v_pref = 0.4", "v_pref = 4.0", r"p\.toml:4: key 'traits\.v_pref': expected a number in"),
    ("v_pref = 0.4", 'v_pref = {dist = "gamma", k = 1}', r"traits\.v_pref': dist must be"),
    ("v_pref = 0.4", 'v_pref = {dist = "normal", mean = 0.4}', r"needs mean, sd"),
    # every draw would be clipped to 0: a pool that never moves, refused
    ("v_pref = 0.4", 'v_pref = {dist = "normal", mean = -0.2, sd = 0.02}',
     r"p\.toml:4: key 'traits\.v_pref': mean -0\.2 lies outside the range \[0, 1\]"),
    ("v_pref = 0.4", 'v_pref = {dist = "lognormal", median = 0.6, sigma = 0.1, high = 0.5}',
     r"median 0\.6 lies outside the range \[0, 0\.5\]"),
    ("v_pref = 0.4", "speed = 0.4", r"p\.toml:4: key 'traits\.speed': unknown trait"),
    ("dwell_s = 2.0\n", "", r"key 'kind\[0\]': kind 'expert' has no value for trait\(s\) dwell_s"),
    ('name = "expert"', 'name = "expert"\nweight = -1',
     r"p\.toml:17: key 'kind\[0\]\.weight': expected a number in \(0, 1e\+06\]"),
])
def test_bad_pool_file(tmp_path, old, new, match):
    assert old in POOL
    p = _write(tmp_path, POOL.replace(old, new), "p.toml")
    with pytest.raises(DataError, match=match):
        load_pool(p)


def test_public_names():
    assert am.load_circuit("corridor").name == "corridor"
    assert am.load_pool("experienced").name == "experienced"
