"""The simulator's documented seed streams (``assistme_study.sim.study``'s module notes):
participant ``i`` owns ``SeedSequence(seed, spawn_key=(i,))``; its child ``(i, 0)`` draws the
traits and the order of conditions, its child ``(i, 1 + c)`` the trial in the ``c``-th
condition of ``conditions``.

Only the public behaviour is used: ``simulate_study`` and the public ``sim.pool``
functions ``draw_participant`` and ``load_pool``. The references are NumPy's own
``SeedSequence`` drawn here, and the property that participants of different root seeds are
different people.
"""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from sim_fixtures import tiny_circuit

import assistme_study as am
from assistme_study.sim.pool import TRAITS, draw_participant, load_pool

N = 3


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return tiny_circuit(tmp_path_factory.mktemp("circ"))


@pytest.fixture(scope="module")
def studies(tiny):
    return {s: am.simulate_study(N, seed=s, circuit=tiny) for s in (7, 8)}


def _trajectories(res):
    out = {}
    for (p, c), g in res.logs.groupby(["participant", "condition"], sort=False):
        out[(p, c)] = g[["x_m", "y_m", "heading_rad"]].to_numpy()
    return out


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b)


def test_participants_of_seeds_7_and_8_are_different_people(studies):
    pools = {s: r.pool.set_index("participant") for s, r in studies.items()}
    trajs = {s: _trajectories(r) for s, r in studies.items()}
    people = [(s, p) for s in (7, 8) for p in pools[s].index]
    assert len(people) == 2 * N
    assert any(pools[7][t].nunique() > 1 for t in TRAITS), "the pool draws no trait"
    for (s1, p1), (s2, p2) in itertools.combinations(people, 2):
        t1 = pools[s1].loc[p1, list(TRAITS)].to_numpy(dtype=float)
        t2 = pools[s2].loc[p2, list(TRAITS)].to_numpy(dtype=float)
        assert not np.array_equal(t1, t2), (s1, p1, s2, p2)
        for c in studies[7].trials.conditions:
            assert not _same(trajs[s1][(p1, c)], trajs[s2][(p2, c)]), (s1, p1, s2, p2, c)


def test_the_documented_stream_draws_each_participants_traits_and_order(studies):
    pool = load_pool("experienced")
    for seed, res in studies.items():
        conds = res.trials.conditions
        for i, row in enumerate(res.pool.to_dict(orient="records")):
            ss = np.random.default_rng(
                np.random.SeedSequence(seed, spawn_key=(i,)).spawn(1 + len(conds))[0])
            drawn = draw_participant(pool, ss)
            order = ss.permutation(len(conds))
            assert row["kind"] == drawn["kind"]
            for t in TRAITS:
                assert row[t] == drawn[t], (seed, i, t)
            assert row["order"] == " ".join(conds[k] for k in order)


def test_the_participant_stream_is_the_ith_spawned_child():
    # the notes' equivalence: SeedSequence(seed, spawn_key=(i,)) is SeedSequence(seed).spawn's
    # i-th child (NumPy's definition, checked as the notes state it)
    for seed in (0, 7, 8):
        kids = np.random.SeedSequence(seed).spawn(5)
        for i, kid in enumerate(kids):
            direct = np.random.SeedSequence(seed, spawn_key=(i,))
            assert np.array_equal(kid.generate_state(4), direct.generate_state(4))


def test_each_trial_stream_follows_the_conditions_position_not_its_name(tiny):
    # without a practice effect and with the same controller under every name, a trial
    # depends only on the participant's traits and its stream (i, 1 + c): listing the
    # conditions in another order swaps which name drives which stream
    pool = replace(load_pool("experienced"), practice=0.0)
    ctrls = {"A": am.NA(), "B": am.NA()}
    ab = am.simulate_study(2, seed=3, circuit=tiny, pool=pool, controllers=ctrls,
                           conditions=["A", "B"])
    ba = am.simulate_study(2, seed=3, circuit=tiny, pool=pool, controllers=ctrls,
                           conditions=["B", "A"])
    ta, tb = _trajectories(ab), _trajectories(ba)
    for p in ("P001", "P002"):
        assert _same(ta[(p, "A")], tb[(p, "B")])          # both the first condition
        assert _same(ta[(p, "B")], tb[(p, "A")])
        assert not _same(ta[(p, "A")], ta[(p, "B")])      # streams (i, 1) and (i, 2) differ


def test_a_trial_stream_does_not_depend_on_when_the_condition_is_driven(tiny):
    # the stream of condition c is (i, 1 + c) whether c is driven first or later: without
    # a practice effect, a participant's A trial is the same in a study of A alone (where A
    # is always driven first) and in a study of A and B, for the participants who drove B
    # first there
    pool = replace(load_pool("experienced"), practice=0.0)
    alone = am.simulate_study(3, seed=5, circuit=tiny, pool=pool,
                              controllers={"A": am.NA()}, conditions=["A"])
    both = am.simulate_study(3, seed=5, circuit=tiny, pool=pool,
                             controllers={"A": am.NA(), "B": am.NA()}, conditions=["A", "B"])
    later = [r["participant"] for r in both.pool.to_dict(orient="records")
             if r["order"].split()[0] == "B"]
    assert later, "no participant drove A second: choose another seed"
    ta, tb = _trajectories(alone), _trajectories(both)
    for p in alone.pool["participant"]:
        assert _same(ta[(p, "A")], tb[(p, "A")]), p
