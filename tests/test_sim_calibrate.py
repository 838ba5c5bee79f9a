"""Calibration of a simulated pool to a study (issue 20): recovery, round trips, bad input."""

import tomllib

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli

import assistme_study as am
from assistme_study.sim.calibrate import calibrate_pool, draw_pool, pool_toml
from assistme_study.sim.pool import load_pool


def _pool(v_mean, v_sd, steer):
    base = load_pool("experienced")
    kname, w, traits = base.kinds[0]
    traits = {t: (dict(s) if isinstance(s, dict) else s) for t, s in traits.items()}
    traits["v_pref"].update(mean=v_mean, sd=v_sd, low=0.15, high=0.715)
    traits["steer_noise"]["median"] = steer
    from dataclasses import replace

    return replace(base, kinds=((kname, w, traits),), calibration=None, name="truth")


def test_calibration_recovers_the_generating_parameters():
    # a "study" of 40 participants simulated with known traits (its own seed); the fit uses
    # other seeds and must find the generating values -- the collision-driving steering
    # noise among them -- within its 95 % intervals, and converge
    truth = (0.60, 0.05, 0.10)
    study = am.simulate_study(40, seed=11, pool=_pool(*truth), controller_set="paper",
                              conditions=["NA"], logs=False)
    res = calibrate_pool(study.trials, seed=3, simulated=40, bootstrap=20)
    assert res.settings["converged"] and res.settings["corrected"], res.notes
    p = res.parameters.set_index("parameter")
    for name, value in zip(("v_pref_mean", "v_pref_sd", "steer_noise_median"), truth,
                           strict=True):
        assert p.loc[name, "lo"] <= value <= p.loc[name, "hi"], (name, p.loc[name].to_dict())
    # the location is pinned down tightly by 40 participants
    assert abs(p.loc["v_pref_mean", "estimate"] - 0.60) < 0.03
    # the corrected surfaces reproduce the observed moments (the fit has converged)
    m = res.moments[(res.moments["condition"] == "NA")].set_index("moment")
    t = study.summary["time_s"].to_numpy()
    assert m.loc["time_mean_s", "observed"] == pytest.approx(t.mean())
    assert any(n.startswith("fitted moments (surfaces, corrected) off the observed by +0.00")
               or "off the observed by -0.00" in n for n in res.notes), res.notes


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "cal"
    r = run_cli(*["calibrate", "data/paper_trials_long.csv", "--out", str(out), "--budget", "3",
                 "--simulated", "40", "--bootstrap", "20"])
    assert r.returncode == 0, r.stderr
    return out, r


def test_calibrate_writes_the_three_files_and_they_load(calibrated):
    out, r = calibrated
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "calibration.csv", "calibration.png", "pool.toml"]
    tab = pd.read_csv(out / "calibration.csv", keep_default_na=False, na_values=[""])
    # observed moments recomputed from the paper's table (Table data-col), not from the code
    na = tab[(tab["condition"] == "NA")].set_index("moment")["observed"]
    t = np.array([111, 125, 102, 110.0])
    assert na["time_mean_s"] == pytest.approx(t.mean())
    assert na["time_sd_s"] == pytest.approx(t.std(ddof=1))
    assert na["collision_rate"] == pytest.approx(0.5)
    diff = tab[tab["condition"] == "ASC-RB"].iloc[0]
    assert diff["observed"] == pytest.approx(np.mean([132 - 143, 136 - 142, 133 - 142,
                                                      148 - 172]))
    assert set(tab.loc[tab["role"] == "prediction", "condition"]) >= {"RB", "ASC"}
    assert (tab["lo"] <= tab["hi"]).all()
    pool = load_pool(out / "pool.toml")
    assert pool.calibration["controller_set"] == "paper"
    assert "ASC-RB mean within-participant time difference (s): the simulator predicts" in \
        r.stdout


def test_calibrate_then_simulate_reproduces_the_study(calibrated):
    out, _ = calibrated
    res = am.simulate_study(40, seed=21, pool=out / "pool.toml", conditions=["NA"])
    assert res.settings["controller_set"] == "paper"  # the set it was calibrated with
    t = res.summary["time_s"]
    study = np.array([111, 125, 102, 110.0])
    se = study.std(ddof=1) / 2
    assert abs(t.mean() - study.mean()) < 2.5 * se + 2.0
    assert 0.5 <= t.std(ddof=1) / study.std(ddof=1) <= 2.0


def test_calibration_is_deterministic(tmp_path):
    args = ["calibrate", "data/paper_trials_long.csv", "--budget", "1", "--simulated", "6",
            "--bootstrap", "10", "--seed", "5"]
    r1 = run_cli(*args, "--out", str(tmp_path / "a"))
    r2 = run_cli(*args, "--out", str(tmp_path / "b"))
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    for f in ("pool.toml", "calibration.csv", "calibration.png"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_pool_toml_round_trips_through_tomllib():
    p = load_pool("experienced")
    text = pool_toml(p, header="a header\nover two lines")
    doc = tomllib.loads(text)
    from assistme_study.sim.pool import pool_from_dict

    q = pool_from_dict(doc, source="x.toml", text=text)
    assert q.kinds == p.kinds and q.practice == p.practice and q.name == p.name
    assert q.calibration == p.calibration


def test_draw_pool_follows_the_calibration_covariance():
    p = load_pool("experienced")
    cal = p.calibration
    names = list(cal["parameters"])
    rng = np.random.default_rng(0)
    xs = []
    for _ in range(400):
        q = draw_pool(p, rng)
        tr = q.kinds[0][2]
        xs.append([tr["v_pref"]["mean"], tr["v_pref"]["sd"],
                   np.log(tr["steer_noise"]["median"])])
    xs = np.array(xs)
    cov = np.asarray(cal["covariance"])
    # draws kept within the bounds: the location's marginal is the normal of the stored
    # estimate and variance clipped to its bounds (its sd computed here on a quantile grid)
    from scipy.stats import norm

    assert names[0] == "v_pref_mean"
    par = cal["parameters"]["v_pref_mean"]
    grid = par["estimate"] + np.sqrt(cov[0, 0]) * norm.ppf((np.arange(20000) + 0.5) / 20000)
    expected = np.clip(grid, par["bound_lo"], par["bound_hi"]).std()
    assert xs[:, 0].std() == pytest.approx(expected, rel=0.2)
    assert np.all(xs[:, 0] <= par["bound_hi"] + 1e-12)


@pytest.mark.parametrize(("args", "msg"), [
    (["--conditions", "XX"], "not in the study's conditions"),
    (["--budget", "0"], "--budget"),
])
def test_calibrate_bad_input_is_one_line_exit_2(tmp_path, args, msg):
    out = tmp_path / "o"
    r = run_cli(*["calibrate", "data/paper_trials_long.csv", "--out", str(out), *args])
    assert r.returncode == 2
    assert msg in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_calibrate_bad_file(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,condition,time_s,collisions\n1,NA,abc,0\n", encoding="utf-8")
    r = run_cli(*["calibrate", str(bad), "--out", str(tmp_path / "o")])
    assert r.returncode == 2 and "bad.csv" in r.stderr
