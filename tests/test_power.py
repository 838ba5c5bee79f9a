"""Monte Carlo power: rejection counts equal a study-by-study recomputation with the
single-study functions, sizes under H0 match exact enumeration, Wilson intervals match
statsmodels, results do not depend on the engine, the cache resumes a sweep."""

import itertools
import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import rankdata

import assistme_study as am
from assistme_study import planning as pw
from assistme_study.errors import DataError, ParameterError
from assistme_study.planning import cache, engines, options
from assistme_study.stats import durbin_conover, exact_friedman_pvalue, friedman

PAPER = "data/paper_trials_long.csv"


def frame_from_blocks(blocks, conds=("NA", "RB", "ASC")):
    rows = []
    for i, b in enumerate(blocks):
        for j, c in enumerate(conds):
            rows.append({"participant": f"p{i}", "condition": c, "time_s": float(b[j, 0]),
                         "collisions": float(b[j, 1])})
    return am.trials_from_frame(pd.DataFrame(rows))


def synthetic(b=30, seed=0):
    rng = np.random.default_rng(seed)
    t = 100 + rng.normal(size=(b, 3)) * 10 + np.array([0, 8, 4])
    c = rng.poisson(1.0, size=(b, 3))
    return np.stack([t, c], axis=-1)


def test_wilson_matches_statsmodels():
    from statsmodels.stats.proportion import proportion_confint

    for x, n in [(0, 20), (3, 20), (20, 20), (1337, 2000), (1, 7)]:
        lo, hi = pw.wilson_interval(x, n)
        ref = proportion_confint(x, n, alpha=0.05, method="wilson")
        assert float(lo) == pytest.approx(ref[0], abs=1e-12)
        assert float(hi) == pytest.approx(ref[1], abs=1e-12)


def test_rounds_notes_name_exactly_the_sizes_that_grew_and_stayed_undecided():
    # the notes on the Monte Carlo rounds hold only where their condition does: a size grew
    # past the first round when its Wilson interval (statsmodels) held a target; undecided
    # when it still does at the cap; no such note where the first round decided every size
    from statsmodels.stats.proportion import proportion_confint

    def straddles(rejections, studies):
        lo, hi = proportion_confint(rejections, studies, alpha=0.05, method="wilson")
        return any(lo < t <= hi for t in (0.8, 0.9))

    kw = dict(participants=[2, 4, 6, 8, 12, 24], studies=100, max_studies=400, seed=3,
              tests="chi2", method="monte-carlo")
    res = pw.power(PAPER, metrics="collisions", **kw)
    rows = res.rows.sort_values("n")
    grown = [int(r.n) for r in rows.itertuples() if r.studies > 100]
    undecided = [int(r.n) for r in rows.itertuples()
                 if r.studies == 400 and straddles(r.rejections, r.studies)]
    assert grown and undecided and len(grown) < len(rows)     # the case tests both notes
    assert all(not straddles(r.rejections, r.studies) for r in rows.itertuples()
               if r.studies < 400)
    said = [n for n in res.notes if n.startswith(("Monte Carlo studies were added", "at n ="))]
    assert said == [f"Monte Carlo studies were added (in seeded rounds, up to 400) until every "
                    f"interval lay on one side of 80% and 90%, at n = "
                    f"{', '.join(map(str, grown))}",
                    f"at n = {', '.join(map(str, undecided))} some interval still contains a "
                    f"target after 400 studies (undecided)"]
    decided = pw.power(PAPER, metrics="time", **kw)
    assert (decided.rows.studies == 100).all()
    assert all(not straddles(r.rejections, 100) for r in decided.rows.itertuples())
    assert not [n for n in decided.notes if "seeded rounds" in n or "undecided" in n]


def long_of(x, conds):
    b, k = x.shape
    return pd.DataFrame({"participant": np.repeat(np.arange(b), k),
                         "condition": pd.Categorical(np.tile(conds, b), categories=conds),
                         "y": x.ravel()})


def documented_indices(rng, B, m, n, uncertainty):
    """The module's documented draws of the blocks of m studies of n."""
    if uncertainty == "none":
        return rng.integers(0, B, size=(m, n))
    w = rng.dirichlet(np.ones(B), size=m)
    u = rng.random((m, n))
    cw = np.cumsum(w, axis=1)
    return np.array([[min(int(np.sum(cw[s] <= u[s, i])), B - 1) for i in range(n)]
                     for s in range(m)])


@pytest.mark.parametrize(("null", "uncertainty"), [(False, "none"), (True, "none"),
                                                   (False, "bayesian-bootstrap")])
def test_counts_equal_study_by_study_recomputation(null, uncertainty):
    # the documented streams: SeedSequence(seed, spawn_key=(n, chunk, null)), then
    # integers(0, B, (m, n)) for the blocks (or Dirichlet weights and uniforms) and, under
    # H0, argsort(random((m, n, k)))
    blocks = synthetic(12)
    trials = frame_from_blocks(blocks)
    n, studies, chunk, seed, level = 5, 10, 6, 7, 0.1
    res = pw.power(trials, participants=[n], studies=studies, chunk_size=chunk, seed=seed,
                   level=level, null=null, p_adjust="holm", alpha=5, method="monte-carlo",
                   max_studies=studies, source_uncertainty=uncertainty)
    conds = ["NA", "RB", "ASC"]
    expect = {}
    for c in range(2):
        m = min(chunk, studies - c * chunk)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n, c, int(null))))
        idx = documented_indices(rng, len(blocks), m, n, uncertainty)
        order = np.argsort(rng.random((m, n, 3)), axis=-1) if null else None
        for s in range(m):
            x = blocks[idx[s]]
            if null:
                x = np.stack([x[i, order[s, i]] for i in range(n)])
            for metric, v in (("score", x[..., 0] + 5 * x[..., 1]), ("time", x[..., 0]),
                              ("collisions", x[..., 1])):
                f = friedman(long_of(v, conds), dv="y", exact=False)
                ex = exact_friedman_pvalue(v)[0]
                ph = durbin_conover(long_of(v, conds), dv="y", p_adjust="holm").table
                # degenerate: every block ranks the conditions alike, not all tied
                r = rankdata(v, axis=1)
                same = bool((r == r[0]).all()) and not bool((v == v[:, :1]).all())
                # Iman-Davenport's F is infinite there; such a study is decided by its exact
                # permutation p (the largest statistic the ranks allow)
                hits = {("chi2", ""): f.pvalue, ("exact", ""): ex,
                        ("iman-davenport", ""): ex if same else f.f_pvalue}
                for a, bb, p in zip(ph["a"], ph["b"], ph["p_adj"], strict=True):
                    hits[("conover", f"{a}-{bb}")] = p
                for key, p in hits.items():
                    con = key[0] == "conover"
                    cell = expect.setdefault((metric, *key), [0, 0 if con else None,
                                                              None if key[0] in ("chi2", "exact")
                                                              else 0])
                    cell[0] += p <= level
                    if con:
                        cell[1] += (p <= level) and not same
                    if cell[2] is not None:
                        cell[2] += same
    got = {(r.metric, r.test, r.pair): [
        r.rejections,
        None if np.isnan(r.power_excluding_degenerate)
        else round(r.power_excluding_degenerate * r.studies),
        None if pd.isna(r.degenerate) else r.degenerate] for r in res.rows.itertuples()}
    assert got == expect


def test_chi2_size_at_n4_matches_exact_enumeration():
    # P(chi2_F >= 5.991) under H0 for b = 4, k = 3 without ties, by enumerating (3!)^4
    perms = list(itertools.permutations([1, 2, 3]))
    hits = 0
    for arr in itertools.product(perms, repeat=4):
        R = np.sum(arr, axis=0)
        chi2 = 12 / (4 * 3 * 4) * (R**2).sum() - 3 * 4 * 4
        hits += chi2 >= 5.991464547107979
    size = hits / 6**4                                       # 0.0694, not 0.05
    trials = frame_from_blocks(synthetic(40, seed=3))
    res = pw.power(trials, participants=[4], studies=4000, null=True, metrics="time",
                   tests="chi2,exact", seed=2, method="monte-carlo")
    row = res.rows.set_index("test").loc["chi2"]
    assert row.ci_low <= size <= row.ci_high
    assert size > 0.06                                     # the approximation is liberal
    ex = res.rows.set_index("test").loc["exact"]
    assert ex.ci_low <= 0.05                               # exact test keeps its level


def test_power_monotone_effect_and_min_n_is_decided():
    blocks = synthetic(60, seed=1)
    blocks[:, 1, 0] += 15                                   # RB much slower: a real effect
    res = pw.power(frame_from_blocks(blocks), participants=[4, 8, 16], studies=300,
                   max_studies=4800, metrics="time", tests="chi2", seed=1, method="monte-carlo")
    p = res.rows["power"].to_numpy()
    assert (res.rows["method"] == "monte-carlo").all()
    assert p[0] < p[-1] and p[-1] > 0.95
    for r in res.min_n.itertuples():
        rows = res.rows.sort_values("n")
        above = rows.loc[rows["ci_low"] >= r.target, "n"]
        below = rows.loc[rows["ci_high"] < r.target, "n"]
        # every size lies on one side of the target unless the cap was reached
        for row in rows.itertuples():
            straddles = row.ci_low < r.target <= row.ci_high
            assert not straddles or row.studies == 4800
        if r.bound in ("exact", "at_most"):
            assert r.n == above.min() and set(rows.n[rows.n < r.n]) <= set(below)
            assert (r.bound == "at_most") == (r.n == 4)
        elif r.bound == "not_reached":
            assert len(below) == 3


@pytest.mark.parametrize("method", ["monte-carlo", "auto"])
def test_sizes_are_independent_of_the_other_sizes_in_the_sweep(method):
    a = pw.power(PAPER, participants=[6, 8], studies=300, seed=4, metrics="collisions",
                 method=method)
    b = pw.power(PAPER, participants=[8], studies=300, seed=4, metrics="collisions",
                 method=method)
    pd.testing.assert_frame_equal(a.rows[a.rows.n == 8].reset_index(drop=True), b.rows)


def test_json_keys_and_am_power_callable_after_module_import():
    import assistme_study.planning  # noqa: F401 - the module of the function, not am.power

    res = am.power(PAPER, participants=[4, 6], studies=20, max_studies=20, seed=1)
    d = res.to_dict()
    for key in ("level", "alpha", "tests", "metrics", "rows", "min_n", "seed", "engine",
                "source_uncertainty", "max_studies"):
        assert key in d
    assert d["source_uncertainty"] == "bayesian-bootstrap"       # the default for trials
    assert set(d["rows"][0]) >= {"n", "metric", "test", "studies", "rejections", "power",
                                 "ci_low", "ci_high", "method", "degenerate",
                                 "power_excluding_degenerate"}
    assert set(d["min_n"][0]) >= {"metric", "test", "target", "n", "bound"}
    assert {r["method"] for r in d["rows"]} == {"exact", "monte-carlo"}
    for r in d["rows"]:                       # an exact row has no Monte Carlo counts
        assert (r["studies"] is None) == (r["method"] == "exact")
        # degenerate studies (zero rank variance) matter to Iman-Davenport and Conover only;
        # the share excluding them to Conover only (new-user review 10: null, not 0.0)
        has_deg = r["test"] in ("iman-davenport", "conover")
        assert (r["degenerate"] is None) == (r["method"] == "exact" or not has_deg)
        assert (r["degenerate_rate"] is None) == (not has_deg)
        assert (r["power_excluding_degenerate"] is None) == (r["test"] != "conover")
    json.dumps(d, allow_nan=False)
    assert d["tests"] == list(pw.TESTS) and d["metrics"] == list(pw.METRIC_NAMES)


def test_am_power_is_a_plain_function_with_its_signature_and_docstring():
    # issue 23: am.power was a module made callable, help() showed the module and
    # (*args, **kwargs); now it is the function itself, and assistme_study.power is gone
    import importlib
    import inspect
    import pydoc

    assert am.power is pw.power and inspect.isfunction(am.power)
    params = inspect.signature(am.power).parameters
    assert list(params)[:3] == ["trials", "pool", "effect"]
    assert {"participants", "studies", "max_studies", "seed", "null", "tests", "metrics",
            "pool_draws", "log"} <= set(params)
    assert params["seed"].default == 1 and params["studies"].default == 2000
    assert params["participants"].kind is inspect.Parameter.KEYWORD_ONLY
    assert not any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params.values())
    text = pydoc.render_doc(am.power, renderer=pydoc.plaintext)
    assert "function power in module assistme_study.planning" in text
    assert "participants: 'Sequence[int]' = (4, 6, 8, 12, 16, 24, 32)" in text
    assert "seed: 'int' = 1" in text and "pool_draws: 'int' = 10" in text
    assert "Power (or, with ``null=True``, size) of Friedman's and Conover's tests." in text
    assert "Parameters" in text and "Returns" in text and "*args" not in text
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("assistme_study.power")


def test_cache_resumes_an_interrupted_sweep(tmp_path, monkeypatch):
    kw = dict(participants=[4, 6], studies=100, chunk_size=25, seed=3, metrics="collisions",
              method="monte-carlo", max_studies=100)
    ref = pw.power(PAPER, **kw)
    calls = []
    real = pw.run_chunk

    def counting(*a):
        calls.append(a[2:4])
        return real(*a)

    monkeypatch.setattr(engines, "run_chunk", counting)

    def stop(done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pw.power(PAPER, cache=tmp_path, progress=stop, **kw)
    assert len(list(tmp_path.glob("*.json"))) == 3
    calls.clear()
    res = pw.power(PAPER, cache=tmp_path, **kw)
    assert len(calls) == 8 - 3                              # only the missing chunks ran
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    calls.clear()
    pw.power(PAPER, cache=tmp_path, **kw)
    assert calls == []


def test_dask_local_cluster_gives_the_same_bytes():
    pytest.importorskip("distributed")
    # rounds (60 -> 120 -> 240 studies) and an exact size: the rounds depend only on the
    # counts of the rounds before, not on the order in which the chunks finish
    kw = dict(participants=[4, 8], studies=60, max_studies=240, chunk_size=20, seed=5,
              metrics="score,collisions", method="monte-carlo", tests="chi2,conover")

    def blob(r):
        d = r.to_dict()
        d.pop("engine")
        return json.dumps(d, sort_keys=True).encode()

    local = pw.power(PAPER, **kw)
    one = pw.power(PAPER, workers=1, processes=False, **kw)
    two = pw.power(PAPER, workers=2, processes=False, **kw)
    assert blob(local) == blob(one) == blob(two)
    assert two.engine.startswith("dask LocalCluster (2 workers)")
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, processes=False, dashboard_address="127.0.0.1:0") as cluster:
        there = pw.power(PAPER, scheduler=cluster.scheduler_address, **kw)
    assert blob(there) == blob(local) and there.engine.startswith("dask (")


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"participants": [1]}, ParameterError, "participants must be whole numbers from 2 to 10,000"),
    ({"studies": 0}, ParameterError, "studies must be"),
    ({"metrics": "speed"}, ParameterError, "metrics must be among"),
    ({"tests": "anova"}, ParameterError, "tests must be among"),
    ({"level": 1.0}, ParameterError, r"level must be in \(0, 1\)"),
    ({"level": 0}, ParameterError, r"level must be in \(0, 1\)"),
    ({"alpha": -1}, ParameterError, "alpha must be a finite number >= 0"),
    ({"p_adjust": "sidak"}, ParameterError, "p_adjust must be one of"),
    ({"pairs": ["NA-XX"]}, ParameterError, "not a pair of the conditions"),
    ({"max_studies": 5}, ParameterError, r"max_studies must be >= studies \(10\)"),
    ({"source_uncertainty": "jackknife"}, ParameterError, "source_uncertainty must be one"),
    ({"method": "fast"}, ParameterError, "method must be one of auto, exact, monte-carlo"),
    ({"participants": [10**10]}, ParameterError,
     r"participants: 10,000,000,000 per study is above the cap of 10,000 \(.* TiB"),
    ({"studies": 10**11}, ParameterError,
     r"studies: 100,000,000,000 studies per size is above the cap of 10,000,000 \(the "
     r"sweep would simulate about 1e\+13 participants\)"),
    ({"max_studies": 10**11}, ParameterError, "max_studies: .* above the cap of 10,000,000"),
    ({"participants": [10_000], "chunk_size": 10_000}, ParameterError,
     r"chunk_size: a chunk of 10,000 studies of 10,000 participants x 3 conditions needs "
     r"about .* GiB of memory; the cap is 2\.0 GiB"),
    ({"participants": [5000, 6000, 7000], "max_studies": 10**6}, ParameterError,
     r"max_studies: up to 1,000,000 studies per size would draw about 1\.6e\+11 .* the "
     r"cap is 1e\+10"),
    ({"pool_size": 10**9}, ParameterError, "pool_size: 1,000,000,000 is above the cap"),
    ({"scheduler": "tcp://[::1"}, ParameterError,
     r"scheduler: 'tcp://\[::1' is not a valid address \(Invalid IPv6 URL\)"),
    ({"scheduler": "file:///x"}, ParameterError,
     "scheduler: file:// is not a protocol a Dask scheduler listens on"),
    ({"scheduler": "tcp://host:99999"}, ParameterError, "is not a valid address"),
    ({"scheduler": "tcp://:8786"}, ParameterError, "names no host"),
    ({"scheduler": "host:8786"}, ParameterError, "scheduler must be an address such as"),
    ({"method": "exact", "participants": [40], "null": True}, ParameterError,
     r"method: exact at n = 40 \(score\) has [\d,]+ compositions, above the cap"),
    ({"timeout": 0}, ParameterError, "timeout must be a number of seconds"),
])
def test_bad_parameters(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        pw.power(PAPER, **{"studies": 10, **kwargs})


def test_fewer_than_two_complete_blocks(tmp_path):
    f = tmp_path / "one.csv"
    f.write_text("participant,condition,time_s,collisions\n1,NA,100,0\n1,RB,110,1\n"
                 "1,ASC,105,0\n2,NA,100,0\n")
    with pytest.raises(DataError, match="need at least 2 complete blocks"):
        pw.power(str(f), studies=10)


def test_pool_without_simulator_is_one_clear_error():
    import importlib.util

    if importlib.util.find_spec("assistme_study.sim") is not None:
        pytest.skip("the simulated pool is installed")
    with pytest.raises(ParameterError, match="simulated participant pool"):
        pw.power(pool="impaired", studies=10)


def test_pool_adapter_simulates_once_and_resamples(monkeypatch):
    # the interface of the simulated pool (issue 13): simulate_study(participants=, seed=,
    # pool=) -> object with .trials (a TrialTable)
    import sys
    import types

    calls = []

    def simulate_study(*, participants, seed, pool):
        calls.append((participants, seed, pool))
        rng = np.random.default_rng(seed)
        blocks = np.stack([100 + rng.normal(size=(participants, 3)) * 5 + [0, 9, 4],
                           rng.poisson(0.5, size=(participants, 3))], axis=-1)
        return types.SimpleNamespace(trials=frame_from_blocks(blocks))

    fake = types.ModuleType("assistme_study.sim")
    fake.simulate_study = simulate_study
    monkeypatch.setitem(sys.modules, "assistme_study.sim", fake)
    res = pw.power(pool="impaired", participants=[4, 8], studies=100, pool_size=300, seed=9,
                   metrics="time", tests="chi2", pool_uncertainty="none")
    assert calls == [(300, 9, "impaired")]
    assert res.source.startswith("simulated pool impaired (300 participants, seed 9)")
    assert res.rows["power"].iloc[-1] > res.rows["power"].iloc[0]


def test_pairs_with_hyphenated_labels():
    trials = frame_from_blocks(synthetic(8), conds=("NA", "ASC-2D", "RB"))
    res = pw.power(trials, participants=[4], studies=20, tests="conover", metrics="time",
                   pairs=["ASC-2D-NA", "RB-ASC-2D"])
    assert res.rows["pair"].tolist() == ["NA-ASC-2D", "ASC-2D-RB"]


# --------------------------------------------------------------------------------------------
# decided where it matters: rounds, bounds, independence of the schedule
# --------------------------------------------------------------------------------------------
def integer_study(B=10, k=4, seed=21):
    """10 participants x 4 conditions with integer (Poisson) collisions: many ties."""
    rng = np.random.default_rng(seed)
    c = rng.poisson(np.linspace(1.5, 0.4, k), size=(B, k)).astype(float)
    conds = [f"c{j}" for j in range(k)]
    rows = [{"participant": f"p{i}", "condition": cond, "time_s": 100.0 + i + j,
             "collisions": c[i, j]} for i in range(B) for j, cond in enumerate(conds)]
    return am.trials_from_frame(pd.DataFrame(rows))


def test_rounds_stop_at_the_cap_and_min_n_says_undecided():
    res = pw.power(integer_study(), participants=[8, 12, 16], studies=500, max_studies=2000,
                   metrics="collisions", tests="chi2", seed=1)
    rows = res.rows.set_index("n")
    for r in rows.itertuples():
        straddles = any(r.ci_low_excluding_degenerate < t <= r.ci_high_excluding_degenerate
                        for t in pw.TARGETS)
        # rounds double the studies; an interval around a target is left only at the cap
        assert r.studies in (500, 1000, 2000)
        assert not straddles or r.studies == 2000
    m90 = res.min_n[res.min_n.target == 0.9].iloc[0]
    below = rows.index[rows.ci_high < 0.9]
    first_open = next(n for n in rows.index if n not in below)
    assert m90.bound == "undecided" and m90.n == first_open
    assert rows.loc[first_open, "studies"] == 2000
    # the answer lies above the last size surely below (sizes between were not tried)
    tried_below = [n for n in below if n < first_open]
    low = tried_below[-1] + 1 if tried_below else None
    at = "" if low == first_open else f" at n = {first_open}"
    above = [n for n in rows.index if n > first_open and rows.loc[n, "ci_low"] >= 0.9]
    if above:
        span = f"between {low} and {above[0]}" if low else f"≤ {above[0]}"
        assert m90.text == f"{span} (undecided at 2,000 studies{at})"
    else:
        assert m90.text == (f"{low} or more (undecided at 2,000 studies{at}; not surely "
                            f"reached within 8–16)")
    assert any("undecided" in note for note in res.notes)


def test_bounds_at_most_and_not_reached_on_the_papers_study():
    # exact everywhere: the paper's score is ranked NA < ASC < RB by all four participants
    res = pw.power(PAPER, participants=[4, 6, 8], metrics="score,collisions",
                   tests="chi2,exact")
    assert (res.rows.method == "exact").all()
    for (metric, test), g in res.min_n.groupby(["metric", "test"]):
        p = res.rows[(res.rows.metric == metric) & (res.rows.test == test)].sort_values("n")
        for r in g.itertuples():
            reach = p.loc[p.power >= r.target, "n"]
            if reach.empty:
                assert (r.bound, r.text) == ("not_reached", "not reached within 4–8")
            elif reach.min() == 4:
                assert (r.bound, r.n, r.text) == ("at_most", 4, "≤ 4")
            else:   # 5 (7) was not tried: the answer lies between 5 and 6 (7 and 8)
                n = reach.min()
                assert (r.bound, r.n, r.text) == ("between", n, f"between {n - 1} and {n}")
    score = res.min_n[(res.min_n.metric == "score") & (res.min_n.test == "chi2")]
    assert score.text.tolist() == ["≤ 4", "≤ 4"]            # issue 21: not "4"


def test_results_do_not_depend_on_the_order_chunks_finish(monkeypatch):
    kw = dict(participants=[8, 12], studies=100, max_studies=400, chunk_size=30,
              metrics="collisions", tests="chi2,exact,conover", seed=2)
    ref = pw.power(integer_study(), **kw)

    def backwards(self, tasks, done_cb):
        for spec, key in reversed(tasks):
            done_cb(key, pw.run_chunk(spec, self.data, *key))

    monkeypatch.setattr(engines._Local, "run", backwards)
    other = pw.power(integer_study(), **kw)
    assert json.dumps(other.to_dict(), sort_keys=True) == json.dumps(ref.to_dict(),
                                                                     sort_keys=True)


def test_log_once_per_size_and_progress_over_chunks():
    lines, ticks = [], []
    pw.power(PAPER, participants=[4, 6], studies=20, max_studies=40, chunk_size=10,
             metrics="collisions", tests="chi2", method="monte-carlo", log=lines.append,
             progress=lambda done, total: ticks.append((done, total)))
    assert [line.split(":")[1].strip() for line in lines] == ["n = 4", "n = 6"]
    assert all(line.startswith("power: n = ") for line in lines)
    assert ticks[-1][0] == ticks[-1][1] and [d for d, _ in ticks] == list(
        range(1, len(ticks) + 1))


# --------------------------------------------------------------------------------------------
# cache chunks you can trust (issue 18)
# --------------------------------------------------------------------------------------------
CORRUPT = ['{"counts":[[99999,-5]]}', "[[1,2,3]]", '"abc"', "null", "[[1e30,2]]",
           "[[1.7,2.2]]", "", "garbage{", "[" * 100_000 + "]" * 100_000, "NaN",
           "\xff\xfe binary"]


def _one_chunk(tmp_path):
    kw = dict(participants=[4], studies=40, max_studies=40, chunk_size=20, seed=3,
              metrics="collisions", tests="chi2,conover", method="monte-carlo")
    ref = pw.power(PAPER, cache=tmp_path, **kw)
    files = sorted(tmp_path.glob("power-*.json"))
    assert len(files) == 2
    return kw, ref, files[0]


@pytest.mark.parametrize("content", CORRUPT)
def test_a_corrupt_chunk_is_recomputed_and_counted(tmp_path, content):
    kw, ref, f = _one_chunk(tmp_path)
    f.write_bytes(content.encode("utf-8", "surrogateescape") if "\xff" not in content
                  else b"\xff\xfe binary")
    res = pw.power(PAPER, cache=tmp_path, **kw)
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    assert [n for n in res.notes if n.startswith("cache:")] == [
        f"cache: 1 chunk in {tmp_path} did not verify (edited, corrupt or of other "
        f"parameters) and was recomputed"]
    again = pw.power(PAPER, cache=tmp_path, **kw)           # rewritten: it verifies now
    assert not any(n.startswith("cache:") for n in again.notes)


@pytest.mark.parametrize("edit", ["counts", "counts+checksum", "params", "extra"])
def test_an_edited_chunk_is_never_reused(tmp_path, edit):
    kw, ref, f = _one_chunk(tmp_path)
    doc = json.loads(f.read_text())
    if edit == "params":
        doc["params"] = "0" * 64
    elif edit == "extra":
        doc["counts"][0].append([0, 0, 0])
        doc["checksum"] = cache._checksum(doc["params"], doc["counts"], doc["exact_method"])
    elif edit == "counts":          # other valid counts: only the checksum shows the edit
        rej = doc["counts"][0][0][0]
        doc["counts"][0][0] = [rej + 1, rej + 1, 0] if rej < 20 else [19, 19, 0]
    else:                           # checksum recomputed, but 21 rejections of 20 studies
        doc["counts"][0][0] = [21, 21, 0]
        doc["checksum"] = cache._checksum(doc["params"], doc["counts"], doc["exact_method"])
    f.write_text(json.dumps(doc))
    res = pw.power(PAPER, cache=tmp_path, **kw)
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    assert any(n.startswith("cache: 1 chunk") for n in res.notes)


def test_cache_entries_that_are_not_files(tmp_path):
    kw, ref, f = _one_chunk(tmp_path)
    f.unlink()
    f.mkdir()                                                  # a folder of that name
    res = pw.power(PAPER, cache=tmp_path, **kw)
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    assert any(n.startswith("cache: 1 chunk in") for n in res.notes)
    assert f"cache: 1 chunk could not be stored in {tmp_path} (not writable there); the " \
           f"results are complete" in res.notes
    assert f.is_dir() and not list(f.iterdir())                # left as it was


def test_cache_chunk_that_is_a_symlink_is_not_followed(tmp_path):
    kw, ref, f = _one_chunk(tmp_path)
    elsewhere = tmp_path.parent / f"{tmp_path.name}-elsewhere.json"
    elsewhere.write_text(f.read_text())
    f.unlink()
    f.symlink_to(elsewhere)
    res = pw.power(PAPER, cache=tmp_path, **kw)
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    assert any(n.startswith("cache: 1 chunk") for n in res.notes)


# --------------------------------------------------------------------------------------------
# workers, the effect's parameters
# --------------------------------------------------------------------------------------------
def test_workers_above_the_cores_are_capped_with_a_note(monkeypatch):
    # the cluster is not started here (the CLI test starts a real one): the engine records
    # the workers it was given and runs the chunks in this process
    pytest.importorskip("distributed")
    monkeypatch.setattr(options, "cores", lambda: 2)
    asked = []

    class Recorder(engines._Local):
        def __init__(self, *, workers, **_):
            asked.append(workers)
            self.label = f"recorded ({workers})"

    monkeypatch.setattr(engines, "_Dask", Recorder)
    kw = dict(participants=[4], studies=20, max_studies=20, chunk_size=10, seed=1,
              metrics="collisions", tests="chi2", method="monte-carlo")
    res = pw.power(PAPER, workers=1000, **kw)
    assert asked == [2] and res.engine == "recorded (2)"
    assert res.notes[0] == ("workers: 1,000 asked for, capped at this machine's 2 cores "
                            "(more worker processes than cores only wait)")
    assert pw.power(PAPER, workers=2, **kw).notes[0].startswith("source uncertainty")
    pd.testing.assert_frame_equal(res.rows, pw.power(PAPER, **kw).rows)


@pytest.mark.parametrize(("effect", "match"), [
    ({"means": (1.0, 2.0), "sd": -1}, r"effect: sd must be in \(0, 1e6\]"),
    ({"means": (1.0, 2.0), "sd": math.inf}, "effect: sd must be finite"),
    ({"means": (1.0, 2.0, 3.0), "correlation": 1.0}, r"correlation must be in \(-0.5, 1\)"),
    ({"means": (1.0, 2.0, 3.0), "correlation": -0.6}, r"correlation must be in \(-0.5, 1\)"),
    ({"k": 3, "kendall_w": 1.5}, r"effect: kendall_w must be in \(0, 1\)"),
    ({"k": 3, "kendall_w": 0.0}, r"effect: kendall_w must be in \(0, 1\)"),
    ({"means": (1.0, 1.0, 2.0), "kendall_w": 0.9}, "kendall_w 0.9 is not reachable"),
    ({"means": (5.0, 5.0), "kendall_w": 0.3}, "kendall_w needs means that are not all equal"),
    ({"means": (1.0, 2.0), "collisions": (0.1, 0.2, 0.3)},
     "effect: means has 2, collisions has 3 entries; they must agree"),
    ({"means": (1.0, 2.0), "collisions": (0.1, -0.2)}, r"collisions .* must be in \[0, 1000\]"),
    ({"means": (1.0, math.nan)}, "effect: means must be finite"),
    ({"means": (1.0,)}, "effect: need at least 2 conditions, got 1"),
    ({"sd": 3.0}, "effect: give the conditions' means, collision rates"),
    ({"k": 3, "conditions": ("A", "A", "B")}, "effect: conditions must be 3 distinct"),
    ("means=1,2 sd=x", "effect: sd must be a number, got 'x'"),
    ("means=1,two", "effect: means must be comma-separated numbers, got '1,two'"),
    ("speed=3", "effect: expected KEY=VALUE items with KEY among collisions, correlation"),
    ("means=1,2 means=3,4", "effect: means given twice"),
    ("   ", "effect: give at least one KEY=VALUE item"),
    (42, "effect must be an Effect, a dict or a 'KEY=VALUE ...' text"),
    ({"mean": (1.0, 2.0)}, "effect: .*unexpected keyword argument 'mean'"),
])
def test_effect_bad_parameters(effect, match):
    with pytest.raises(ParameterError, match=match):
        pw.power(effect=effect, participants=[4], studies=10)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"source_uncertainty": "bayesian-bootstrap"}, "source_uncertainty: an assumed effect "
                                                   "has no source sample"),
    ({"method": "exact"}, "method: exact enumerates the compositions of a finite source"),
])
def test_effect_options_that_do_not_apply(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        pw.power(effect="kendall_w=0.3 k=3", participants=[4], studies=10, **kwargs)


def test_effect_text_matches_the_dataclass():
    e = pw.Effect.parse("means=130,142,135; sd=12 correlation=0.5 collisions=0.6,0.4,0.2",
                        conditions=["NA", "RB", "ASC"])
    assert e == pw.Effect(means=(130.0, 142.0, 135.0), sd=12.0, correlation=0.5,
                          collisions=(0.6, 0.4, 0.2), conditions=("NA", "RB", "ASC"))
    assert pw.Effect.parse("w=0.3 k=4").kendall_w == 0.3
