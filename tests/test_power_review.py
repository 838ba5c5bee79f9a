"""Power after the new-user and adversarial reviews (issue 21 follow-up): many conditions with
the exact test, how the smallest n is bounded, degenerate studies, what the header says, labels,
refusals; and issue 20 point 4 (the pool's calibration uncertainty carried into power).

Expected values come from outside the code under test: independent permutation loops,
enumerations written here, scipy, and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from clirun import run_cli

from assistme_study.stats import batch


def _permutation_p(x: np.ndarray, rng, n_perm: int) -> float:
    """Friedman's permutation p of one (b, k) study by a plain loop (average ranks)."""
    from scipy.stats import rankdata

    r = np.array([rankdata(row) for row in x])
    b, k = r.shape
    t_obs = ((r.sum(axis=0) - b * (k + 1) / 2) ** 2).sum()
    hits = 0
    for _ in range(n_perm):
        perm = np.array([rng.permutation(row) for row in r])
        hits += ((perm.sum(axis=0) - b * (k + 1) / 2) ** 2).sum() >= t_obs - 1e-9
    return hits / n_perm


# --------------------------------------------------------------------------------------------
# many conditions with the exact test (adversarial review 3)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [14, 20])
def test_exact_pvalues_for_many_conditions_match_a_permutation_loop(k):
    # integer collisions give several tie patterns; k >= 14 made the type codes pass 2**63
    rng = np.random.default_rng(k)
    studies = rng.integers(0, 3, size=(3, 4, k)).astype(float)
    p, method = batch.exact_pvalues(studies, n_resamples=4000, seed=3)
    assert method.startswith("monte carlo")
    loop = np.random.default_rng(100 + k)
    for s in range(studies.shape[0]):
        ref = _permutation_p(studies[s], loop, 1500)
        se = math.sqrt(max(ref * (1 - ref), 1e-4) / 1500 + max(p[s] * (1 - p[s]), 1e-4) / 4000)
        assert abs(p[s] - ref) < 4.5 * se, (s, p[s], ref)


@pytest.mark.parametrize("k", [14, 20])
def test_power_cli_runs_the_exact_test_with_many_conditions(tmp_path, k):
    rng = np.random.default_rng(1)
    lines = ["participant,condition,time_s,collisions"]
    lines += [f"P{p},C{c},{rng.integers(90, 200)},{rng.integers(0, 3)}"
              for p in range(5) for c in range(k)]
    path = tmp_path / f"k{k}.csv"
    path.write_text("\n".join(lines) + "\n")
    r = run_cli("power", "--from", str(path), "-q", "--participants", "4", "--test", "exact",
                "--metric", "time", "--format", "json")
    assert r.returncode == 0, r.stderr
    import json

    row = json.loads(r.stdout)["rows"][0]
    assert row["test"] == "exact" and 0 <= row["power"] <= 1
