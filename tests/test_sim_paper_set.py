"""The simulator's "paper" controller set drives the authors' deployed node, sample for sample.

The expected commands come from an independent, sample-by-sample transcription of the node's
law (the authors' public ROS node, ``sharedControlAlgo``), written here from its definition:
two front sensors, each invalid reading (outside [0.040, 2.838] m) replaced by the last valid
one (initially -1 = "faulty"), ``d = min(r2, r3)``, if negative the other one, if still negative
no assistance; ``x = d_max - d``; quadratic ``f = v_max (x - d_max)^2 / (x_A - d_max)^2`` with
``x_A = d_max - 0.85`` (ASC) or the linear variant ``f = v_max d / 0.85`` (RB); if ``d < 0.85``
and ``v > f`` and ``v_d > f`` then ``v_r = min(v_d, f)``, ``omega_r = omega_d v_r / v_d``.
"""

import numpy as np
import pytest
from sim_fixtures import tiny_circuit

import assistme_study as am

D_MAX, D_MIN, DELTA, V_MAX = 2.838, 0.040, 0.85, 1.6 * 0.44704


def node_commands(raw, v, vd, wd, shape):
    """The node's (v_r, omega_r) for each sample; ``raw`` (n, 2) are the sensors' messages
    (NaN: no message this period, the previous value stays)."""
    cur = [-1.0, -1.0]
    lkv = [-1.0, -1.0]
    out_v, out_w = [], []
    for k in range(len(v)):
        for i in range(2):
            r = raw[k, i]
            if np.isnan(r):
                continue
            if r < D_MIN or r > D_MAX:
                cur[i] = lkv[i]
            else:
                cur[i] = r
                lkv[i] = r
        vr, wr = vd[k], wd[k]
        d = min(cur)
        if d < 0:
            d = max(cur)
        if d >= 0:
            x = D_MAX - d
            x_a = D_MAX - DELTA
            f = (V_MAX * (x - D_MAX) ** 2 / (x_a - D_MAX) ** 2 if shape == "quadratic"
                 else V_MAX * d / DELTA)
            if d < DELTA and v[k] > f and vd[k] > f:
                vr = min(vd[k], f)
                wr = wd[k] * vr / vd[k]
        out_v.append(vr)
        out_w.append(wr)
    return np.array(out_v), np.array(out_w)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paper")
    tiny = tiny_circuit(folder)
    # drivers who do not slow for what is ahead, so that the node has to act
    bold = folder / "bold.toml"
    bold.write_text(
        'name = "bold"\n[traits]\nv_pref = 0.7\nturn_speed = 0.8\nlookahead_m = 0.9\n'
        'caution = 0.0\nsteer_noise = 0.05\nspeed_noise = 0.05\nnoise_tau_s = 1.0\n'
        'reaction_s = 0.3\nlapse_per_min = 0.0\nlapse_s = 1.0\ndwell_s = 1.0\n'
        '[[kind]]\nname = "naughty"\n', encoding="utf-8")
    return [am.simulate_study(2, seed=5, circuit=tiny, controller_set="paper",
                              record_inputs=True),
            am.simulate_study(2, seed=6, circuit=tiny, pool=bold, controller_set="paper",
                              record_inputs=True, max_time_s=60.0),
            # a hall whose start faces a wall 6 m away, side walls 2 m away (> 2.838 m along
            # every ray: no echo), so the trial begins with no valid reading (the node's
            # "both faulty" branch); a box just beside the way makes the node act
            am.simulate_study(2, seed=2, circuit=_hall(folder), pool=bold,
                              controller_set="paper", record_inputs=True, max_time_s=40.0)]


def _hall(folder):
    p = folder / "hall.toml"
    p.write_text("""
name = "hall"
round_trips = 1
[arena]
size = [8.0, 4.0]
[start]
pose = [1.2, 2.0, 0.0]
[[obstacle]]
name = "box"
rect = [5.0, 2.42, 5.5, 2.92]
[route]
outbound = [[6.9, 2.0]]
inbound = [[1.5, 2.0]]
""", encoding="utf-8")
    return p


@pytest.mark.parametrize(("cond", "shape"), [("ASC", "quadratic"), ("RB", "linear"),
                                             ("NA", None)])
def test_paper_set_is_the_deployed_node_sample_for_sample(runs, cond, shape):
    reduced = passthrough_unknown = 0
    for res in runs:
        assert res.settings["controller_set"] == "paper"
        for (p, c), inp in res.settings["_inputs"].items():
            if c != cond:
                continue
            lg = res.logs[(res.logs["participant"] == p) & (res.logs["condition"] == c)]
            vd, wd = lg["vd_mps"].to_numpy(), lg["omegad_radps"].to_numpy()
            assert inp.shape == (len(lg), 3)  # two sensors and the measured speed
            if shape is None:
                ev, ew = vd, wd
            else:
                ev, ew = node_commands(inp[:, :2], inp[:, 2], vd, wd, shape)
            np.testing.assert_allclose(lg["vr_mps"].to_numpy(), ev, rtol=0, atol=1e-12)
            np.testing.assert_allclose(lg["omegar_radps"].to_numpy(), ew, rtol=0, atol=1e-12)
            reduced += int(np.sum(ev < vd - 1e-12))
            bad = (inp[:, :2] < D_MIN) | (inp[:, :2] > D_MAX) | np.isnan(inp[:, :2])
            passthrough_unknown += int(np.all(bad[:1]))
    if shape is not None:
        assert reduced > 20  # the comparison covers the law's reducing branch
        assert passthrough_unknown >= 1  # and a trial starting with no valid reading


def test_paper_set_runs_on_the_study_chair(runs):
    res = runs[0]
    # the node's profile: the speed never exceeds 1.6 mph, the turn rate 1.0 rad/s
    assert res.logs["v_mps"].max() <= V_MAX + 1e-12
    assert res.logs["omega_radps"].abs().max() <= 1.0 + 1e-12
    # readings in whole centimetres, as the node's Int16 message / 100
    inp = np.concatenate(list(res.settings["_inputs"].values()))[:, :2]
    fin = inp[np.isfinite(inp) & (inp > 0)]
    np.testing.assert_allclose(fin * 100, np.round(fin * 100), atol=1e-9)


def test_controller_set_defaults_and_refusals(tmp_path):
    tiny = tiny_circuit(tmp_path)
    a = am.simulate_study(1, seed=1, circuit=tiny, max_time_s=5)
    assert a.settings["controller_set"] == "paper"  # experienced pool -> the study's set
    b = am.simulate_study(1, seed=1, circuit=tiny, max_time_s=5, pool="impaired")
    assert b.settings["controller_set"] == "toolkit"
    with pytest.raises(am.ParameterError, match="controller_set must be one of"):
        am.simulate_study(1, circuit=tiny, controller_set="nope")
    with pytest.raises(am.ParameterError, match="not both"):
        am.simulate_study(1, circuit=tiny, controller_set="paper", controllers={"NA": am.NA()})
