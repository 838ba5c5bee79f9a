"""The rule table of the report's sentences (``report/statements.py``).

Every rule of ``statements.RULES`` has a row here: the data on which its sentence must appear
and the data on which it must not. Each row's condition is also computed in the test, from
the raw data, without the package: means with pandas, ranks with SciPy, exact p-values by
enumerating every within-block arrangement (``tests/brute.py``), Conover p-values with
scikit-posthocs, Shapiro-Wilk with SciPy, Tukey's hinges by hand, the presentation order from
the order column. For every dataset of the table, every post-hoc method (``conover``,
``wilcoxon-exact``, ``sign-flip``) and every metric (score, time, collisions), the sentences
of a rule are asserted to appear exactly for the metrics where its condition holds — so every
row checks its rule's presence on one dataset and its absence on the other datasets too.

The datasets share one integer pattern V across the metrics (time = 100 + 2 V s, collisions
= V, score = time + 5 x collisions = 100 + 7 V), so a pattern built for one metric holds for
all three; the alpha rows use times and collisions that differ.

``test_every_rule_has_its_two_rows`` fails when a rule is added without rows, and
``test_every_sentence_comes_from_a_registered_rule`` when a sentence is added without a rule.
"""

from __future__ import annotations

import ast
import functools
import inspect
import itertools
import math
import warnings

import numpy as np
import pandas as pd
import pytest
import scikit_posthocs as sp
from brute import friedman_exact_p, sign_flip_exact_p
from scipy import stats

import assistme_study as am
from assistme_study.errors import IncompleteBlocksWarning
from assistme_study.report import statements
from assistme_study.report.statements import RULES, study_statements

CONDS = ("NA", "RB", "ASC")
METRICS = ("score", "time", "collisions")
METHODS = ("conover", "wilcoxon-exact", "sign-flip")
ALPHAS = (0, 5, 10)
LEVEL = 0.05
PERMS = list(itertools.permutations([1, 2, 3]))


# --------------------------------------------------------------------------------------------
# the datasets
# --------------------------------------------------------------------------------------------
def _frame(V=None, *, time=None, coll=None, order=None, drop=()):
    """Long trials: time = 100 + 2V, collisions = V unless given; ``order`` one tuple of
    order values (positions or text) per participant; ``drop`` (participant, condition)
    index pairs left out."""
    V = None if V is None else np.asarray(V)
    time = 100.0 + 2 * V if time is None else np.asarray(time, dtype=float)
    coll = V if coll is None else np.asarray(coll)
    rows = []
    for i in range(time.shape[0]):
        for j, c in enumerate(CONDS):
            if (i, j) in drop:
                continue
            row = {"participant": f"P{i + 1}", "condition": c, "time_s": float(time[i, j]),
                   "collisions": int(coll[i, j])}
            if order is not None:
                row["order"] = order[i][j]
            rows.append(row)
    return pd.DataFrame(rows)


STRONG = [[4, 2, 0], [5, 2, 0], [4, 3, 1], [6, 2, 0], [4, 1, 0], [5, 3, 1], [4, 2, 1], [4, 0, 2]]
NULL = [[2, 1, 3], [1, 3, 2], [3, 2, 1], [2, 3, 1], [1, 2, 3], [3, 1, 2], [1, 2, 3]]
LATIN = [[0, 1, 2], [1, 2, 0], [2, 0, 1], [0, 2, 1], [1, 0, 2], [2, 1, 0]]

DATA = {
    # NA > RB > ASC for most participants, one swaps RB and ASC: significant, 8 pairs
    "strong8": _frame(STRONG),
    # no effect, NA the single lowest mean
    "null7": _frame(NULL),
    # a clear effect on 5 participants: Conover below .05, no exact paired test can be
    "small5": _frame(STRONG[:4] + [STRONG[7]]),
    # 7 participants, NA = RB for two: one pair with 5 non-zero differences (its exact
    # tests cannot reach .05), two pairs with 7 (they can)
    "mixed7": _frame([[2, 2, 0], [3, 3, 1], [4, 2, 0], [5, 3, 1], [4, 1, 0], [3, 2, 1],
                      [4, 3, 0]]),
    # every participant ranks NA > RB > ASC (W = 1), 4 participants
    "perfect4": _frame([[4, 2, 0], [5, 3, 1], [6, 2, 0], [4, 1, 0]]),
    # rank sums 9, 10, 17 on 6 blocks: chi-square p .042, exact p .052; unusable order
    "chi2exact6": _frame(np.array([[0, 1, 1, 1, 0, 0], [1, 0, 0, 0, 1, 2],
                                   [2, 2, 2, 2, 2, 1]]).T, order=[("x", "y", "z")] * 6),
    # NA and RB share the lowest mean; everyone drove NA, RB, ASC in that order
    "shared6": _frame(np.array([[0, 1, 0, 1, 0, 1], [1, 0, 1, 0, 1, 0], [2] * 6]).T,
                      order=[(1, 2, 3)] * 6),
    # every arrangement once: equal means and rank sums; completely counterbalanced order
    "alleq6": _frame(LATIN, order=PERMS),
    # every participant's three values equal
    "alltied6": _frame([[i, i, i] for i in range(6)]),
    # RB = ASC in every block; a partly counterbalanced order
    "pairtied6": _frame([[3, 1, 1], [4, 2, 2], [5, 2, 2], [3, 0, 0], [4, 3, 3], [6, 1, 1]],
                        order=[(1, 2, 3), (1, 2, 3), (2, 1, 3), (1, 3, 2), (1, 2, 3),
                               (3, 2, 1)]),
    # NA ranks lowest for five participants but one NA of 20 gives it the highest mean
    # (outlier, non-normal NA); balanced order (three cyclic orders, twice each)
    "meanrank6": _frame([[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3], [0, 2, 4], [20, 1, 2]],
                        order=[(1, 2, 3), (2, 3, 1), (3, 1, 2)] * 2),
    # normal-looking data: Shapiro-Wilk passes for the residuals and every pair's differences
    "param8": _frame([[5, 5, 3], [4, 5, 5], [4, 4, 3], [8, 4, 4], [3, 2, 0], [7, 5, 4],
                      [5, 4, 1], [10, 6, 4]]),
    # times without an effect (NA fastest), collisions with a strong one (NA most): the
    # score's result and its best condition change with alpha
    "alpha7": _frame(time=100 + 2 * np.array(NULL), coll=np.array(STRONG[:7])),
    # every participant's values are their own level plus the same condition effects: the
    # residuals are 0 and every pair's differences constant (Shapiro-Wilk of the conditions
    # computable and not rejecting, the parametric checks not computable)
    "additive8": _frame([[b, b + 5, b + 10] for b in (0, 2, 5, 8, 10, 15, 16, 20)]),
    # every participant has the same values: Shapiro-Wilk computable nowhere
    "same6": _frame([[4, 2, 0]] * 6),
    # strong8 with one participant's RB trial missing
    "incomplete8": _frame(STRONG, drop={(7, 1)}),
    # the drive's position, not the condition, decides: first 4, second 2, third 0
    "position6": _frame([[[4, 2, 0][p - 1] + i % 2 for p in PERMS[i]] for i in range(6)],
                        order=PERMS),
}


# --------------------------------------------------------------------------------------------
# the package's sentences, once per dataset and method
# --------------------------------------------------------------------------------------------
@functools.cache
def _trials(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        return am.trials_from_frame(DATA[name])


@functools.cache
def _sensitivity(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        return am.alpha_sensitivity(_trials(name), list(ALPHAS))


@functools.cache
def _sentences(name, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IncompleteBlocksWarning)
        res = am.analyse(_trials(name), alpha=5, posthoc=method)
    return tuple(study_statements(res, _sensitivity(name)))


def _shown(name, method, rule):
    """The metrics (None: the study) for which the rule's sentence appears."""
    return {s.metric for s in _sentences(name, method) if s.rule == rule}


# --------------------------------------------------------------------------------------------
# the conditions, from the raw data
# --------------------------------------------------------------------------------------------
@functools.cache
def _wide(name, metric, alpha=5.0):
    """participants x conditions of the complete participants."""
    f = DATA[name]
    full = f.groupby("participant")["condition"].nunique() == len(CONDS)
    f = f[f["participant"].isin(full[full].index)]
    value = {"time": f["time_s"], "collisions": f["collisions"].astype(float),
             "score": f["time_s"] + alpha * f["collisions"]}[metric]
    w = f.assign(v=value).pivot(index="participant", columns="condition", values="v")
    return w[list(CONDS)].to_numpy(dtype=float)


def _all_tied(x):
    return bool(np.all(x == x[:, :1]))


@functools.cache
def _exact_p_cached(key, shape):
    return friedman_exact_p(np.frombuffer(key).reshape(shape))


def _exact_p(x):
    return _exact_p_cached(np.ascontiguousarray(x).tobytes(), x.shape)


def _significant(x):
    return _exact_p(x) < LEVEL


def _same_ranks(x):
    r = stats.rankdata(x, axis=1)
    return bool(np.all(r == r[:1]))


def _pairs():
    return list(itertools.combinations(range(len(CONDS)), 2))


def _tied_pairs(x):
    return [(i, j) for i, j in _pairs() if np.all(x[:, i] == x[:, j])]


def _signed_rank_p(d):
    d = np.asarray([v for v in d if v != 0], dtype=float)
    r = stats.rankdata(np.abs(d))
    t = r[d > 0].sum()
    ts = np.array([sum(ri for ri, s in zip(r, sg, strict=True) if s)
                   for sg in itertools.product([True, False], repeat=d.size)])
    return min(1.0, 2 * min(np.mean(ts <= t + 1e-9), np.mean(ts >= t - 1e-9)))


def _pair_p(x, method):
    """Unadjusted two-sided p per pair: scikit-posthocs' Conover; the exact Wilcoxon and
    sign-flip tests by enumerating the sign patterns."""
    if method == "conover":
        if _same_ranks(x):       # zero rank variance: t is inf (p 0) where rank sums differ
            R = stats.rankdata(x, axis=1).sum(axis=0)
            return {(i, j): 0.0 if R[i] != R[j] else 1.0 for i, j in _pairs()}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = sp.posthoc_conover_friedman(x).to_numpy()
        return {(i, j): float(m[i, j]) for i, j in _pairs()}
    out = {}
    for i, j in _pairs():
        d = x[:, i] - x[:, j]
        if not np.any(d):
            out[(i, j)] = 1.0
        elif method == "wilcoxon-exact":
            out[(i, j)] = _signed_rank_p(d)
        else:
            out[(i, j)] = sign_flip_exact_p(d)
    return out


def _n_nonzero(x, i, j):
    return int(np.count_nonzero(x[:, i] != x[:, j]))


def _shapiro_ok(v, scale=None):
    """True / False for Shapiro-Wilk at .05, None when not computable (fewer than 3 values,
    or a spread below 1e-12 of ``scale``: the values' own magnitude unless given)."""
    v = np.asarray(v, dtype=float)
    scale = np.abs(v).max() if scale is None else scale
    if v.size < 3 or np.ptp(v) <= 1e-12 * max(scale, 1e-300):
        return None
    return bool(stats.shapiro(v).pvalue >= LEVEL)


def _parametric_checks(x):
    u = x / np.abs(x).max()
    resid = u - u.mean(axis=1, keepdims=True) - u.mean(axis=0, keepdims=True) + u.mean()
    # residuals and differences are "no spread" relative to the data (1.0 after scaling):
    # the rounding noise of exactly additive data is not a spread
    return [_shapiro_ok(resid.ravel(), 1.0)] + [_shapiro_ok(u[:, i] - u[:, j], 1.0)
                                                for i, j in _pairs()]


def _tukey_outliers(v):
    v = np.sort(np.asarray(v, dtype=float))
    n = v.size
    half = (n + 1) // 2                       # halves including the median when n is odd
    lo, hi = np.median(v[:half]), np.median(v[n - half:])
    step = 1.5 * (hi - lo)
    return bool(np.any((v < lo - step) | (v > hi + step)))


def _order(name):
    """participant -> sequence of conditions, 'unusable', or None without an order column."""
    f = DATA[name]
    if "order" not in f.columns:
        return None
    seqs = {}
    for p, g in f.groupby("participant"):
        try:
            pos = [float(v) for v in g["order"]]
        except ValueError:
            return "unusable"
        seqs[p] = tuple(g["condition"].iloc[np.argsort(pos)])
    return seqs


def _shared_position(name):
    """Some participant's positions are numbers but two of them are equal."""
    f = DATA[name]
    if "order" not in f.columns or _order(name) == "unusable":
        return False
    return any(g["order"].astype(float).nunique() < len(g) for _, g in f.groupby("participant"))


def _design(name):
    seqs = _order(name)
    if seqs is None or seqs == "unusable":
        return seqs
    used = pd.Series([" ".join(s) for s in seqs.values()]).value_counts()
    counts = np.zeros((3, 3), dtype=int)
    for s in seqs.values():
        for pos, c in enumerate(s):
            counts[CONDS.index(c), pos] += 1
    if len(used) == 1:
        return "confounded"
    if len(used) == math.factorial(3) and used.min() == used.max():
        return "complete"
    if np.all(counts == counts[0, 0]):
        return "balanced"
    return "partial"


def _by_position(name, metric):
    """participants x positions: the metric of the drive at each position."""
    seqs = _order(name)
    x = _wide(name, metric)
    parts = sorted(seqs)
    return np.array([[x[parts.index(p), CONDS.index(c)] for c in seqs[p]] for p in parts])


def _metrics(name, pred):
    return {m for m in METRICS if pred(_wide(name, m))}


def _means(x):
    return x.mean(axis=0)


def _n_lowest(v):
    return int(np.sum(np.isclose(v, v.min(), rtol=0, atol=1e-9)))


def _sens_sig(name):
    return [_significant(_wide(name, "score", a)) for a in ALPHAS]


def _best_by_alpha(name):
    return [int(np.argmin(_means(_wide(name, "score", a)))) for a in ALPHAS]


def _pairs_hit(x, method):
    p = _pair_p(x, method)
    tied = _tied_pairs(x)
    return [ij for ij in _pairs() if ij not in tied and p[ij] < LEVEL]


def _degenerate(x, method):
    return method == "conover" and _same_ranks(x)


def _exact_floor_all(x):
    free = [ij for ij in _pairs() if ij not in _tied_pairs(x)]
    return bool(free) and all(2.0 / 2.0 ** _n_nonzero(x, *ij) >= LEVEL for ij in free)


def _informative(x):
    return not _all_tied(x)


SCORE = {"score"}
STUDY = {None}

# rule -> condition(name, method) -> the metrics (None: the study) where it must appear
CONDITIONS = {
    "dropped-listwise": lambda n, m: STUDY if (DATA[n].groupby("participant").size()
                                               < len(CONDS)).any() else set(),
    "best-single": lambda n, m: _metrics(n, lambda x: _n_lowest(_means(x)) == 1),
    "best-shared": lambda n, m: _metrics(n, lambda x: 1 < _n_lowest(_means(x)) < len(CONDS)),
    "best-all-equal": lambda n, m: _metrics(n, lambda x: _n_lowest(_means(x)) == len(CONDS)),
    "all-tied": lambda n, m: _metrics(n, _all_tied),
    "means-ranks-disagree": lambda n, m: _metrics(n, lambda x: _informative(x) and (
        _n_lowest(_means(x)) == 1 and _n_lowest(stats.rankdata(x, axis=1).mean(axis=0)) == 1
        and np.argmin(_means(x)) != np.argmin(stats.rankdata(x, axis=1).mean(axis=0)))),
    "omnibus-significant": lambda n, m: _metrics(n, lambda x: _informative(x)
                                                 and _significant(x)),
    "omnibus-not-significant": lambda n, m: _metrics(n, lambda x: _informative(x)
                                                     and not _significant(x)),
    "chi2-exact-disagree": lambda n, m: _metrics(n, lambda x: _informative(x) and (
        (stats.friedmanchisquare(*x.T).pvalue < LEVEL) != _significant(x))),
    "conover-degenerate": lambda n, m: _metrics(n, lambda x: _informative(x)
                                                and _degenerate(x, m)),
    "pair-tied": lambda n, m: _metrics(n, lambda x: _informative(x) and bool(_tied_pairs(x))),
    "pairs-exploratory": lambda n, m: _metrics(n, lambda x: _informative(x)
                                               and not _significant(x)),
    "pairs-significant": lambda n, m: _metrics(n, lambda x: _informative(x)
                                               and not _degenerate(x, m)
                                               and bool(_pairs_hit(x, m))),
    "pairs-none": lambda n, m: _metrics(n, lambda x: _informative(x) and not _degenerate(x, m)
                                        and not _pairs_hit(x, m)),
    "conover-floor": lambda n, m: _metrics(n, lambda x: m == "conover" and _informative(x)
                                           and any(_n_nonzero(x, *ij) <= 5
                                                   for ij in _pairs_hit(x, m))),
    "exact-floor": lambda n, m: _metrics(n, lambda x: m != "conover" and _informative(x)
                                         and _exact_floor_all(x)),
    "effects": lambda n, m: _metrics(n, _informative),
    "effects-few-pairs": lambda n, m: _metrics(n, lambda x: _informative(x) and any(
        0 < _n_nonzero(x, *ij) < 5 for ij in _pairs())),
    "parametric": lambda n, m: _metrics(n, lambda x: _informative(x) and all(
        c is True for c in _parametric_checks(x))),
    "friedman-floor": lambda n, m: {"score"} & _metrics(
        n, lambda x: _informative(x) and math.factorial(3) ** (1 - x.shape[0]) >= 1e-3),
    "normality-rejected": lambda n, m: _metrics(
        n, lambda x: any(_shapiro_ok(x[:, j]) is False for j in range(3))),
    "normality-not-rejected": lambda n, m: _metrics(
        n, lambda x: any(_shapiro_ok(x[:, j]) is not None for j in range(3))
        and not any(_shapiro_ok(x[:, j]) is False for j in range(3))),
    "skewed": lambda n, m: _metrics(
        n, lambda x: any(_shapiro_ok(x[:, j]) is not None
                         and abs(stats.skew(x[:, j], bias=False)) > 1 for j in range(3))),
    "normality-not-computable": lambda n, m: _metrics(
        n, lambda x: all(_shapiro_ok(x[:, j]) is None for j in range(3))),
    "parametric-not-reported": lambda n, m: _metrics(
        n, lambda x: any(c is False for c in _parametric_checks(x))),
    "parametric-not-computable": lambda n, m: _metrics(
        n, lambda x: any(c is None for c in _parametric_checks(x))),
    "parametric-reported": lambda n, m: _metrics(
        n, lambda x: all(c is True for c in _parametric_checks(x))),
    "outliers": lambda n, m: _metrics(
        n, lambda x: any(_tukey_outliers(x[:, j]) for j in range(3))),
    "alpha-same": lambda n, m: SCORE if len(set(_sens_sig(n))) == 1 else set(),
    "alpha-depends": lambda n, m: SCORE if len(set(_sens_sig(n))) == 2 else set(),
    "alpha-best-changes": lambda n, m: SCORE if len(set(_best_by_alpha(n))) > 1 else set(),
    "order-note": lambda n, m: STUDY if _order(n) == "unusable" or _shared_position(n)
    else set(),
    "order-confounded": lambda n, m: STUDY if _design(n) == "confounded" else set(),
    "order-complete": lambda n, m: STUDY if _design(n) == "complete" else set(),
    "order-balanced": lambda n, m: STUDY if _design(n) == "balanced" else set(),
    "order-partial": lambda n, m: STUDY if _design(n) == "partial" else set(),
    "position-effect": lambda n, m: set() if _design(n) in (None, "unusable") else {
        mt for mt in METRICS if _informative(_by_position(n, mt))
        and _significant(_by_position(n, mt))},
    "position-no-effect": lambda n, m: set() if _design(n) in (None, "unusable") else {
        mt for mt in METRICS if _informative(_by_position(n, mt))
        and not _significant(_by_position(n, mt))},
}

ALL_METRICS = set(METRICS)
# rule: (data on which it must appear, data on which it must not,
#        post-hoc methods and metrics for which it appears on the first)
TABLE = {
    "dropped-listwise": ("incomplete8", "strong8", METHODS, STUDY),
    "best-single": ("strong8", "shared6", METHODS, ALL_METRICS),
    "best-shared": ("shared6", "strong8", METHODS, ALL_METRICS),
    "best-all-equal": ("alleq6", "strong8", METHODS, ALL_METRICS),
    "all-tied": ("alltied6", "strong8", METHODS, ALL_METRICS),
    "means-ranks-disagree": ("meanrank6", "strong8", METHODS, ALL_METRICS),
    "omnibus-significant": ("strong8", "null7", METHODS, ALL_METRICS),
    "omnibus-not-significant": ("null7", "strong8", METHODS, ALL_METRICS),
    "chi2-exact-disagree": ("chi2exact6", "strong8", METHODS, ALL_METRICS),
    "conover-degenerate": ("perfect4", "strong8", ("conover",), ALL_METRICS),
    "pair-tied": ("pairtied6", "strong8", METHODS, ALL_METRICS),
    "pairs-exploratory": ("null7", "strong8", METHODS, ALL_METRICS),
    "pairs-significant": ("strong8", "null7", METHODS, ALL_METRICS),
    "pairs-none": ("null7", "strong8", METHODS, ALL_METRICS),
    "conover-floor": ("small5", "strong8", ("conover",), ALL_METRICS),
    "exact-floor": ("small5", "mixed7", ("wilcoxon-exact", "sign-flip"), ALL_METRICS),
    "effects": ("strong8", "alltied6", METHODS, ALL_METRICS),
    "effects-few-pairs": ("perfect4", "strong8", METHODS, ALL_METRICS),
    "parametric": ("param8", "strong8", METHODS, ALL_METRICS),
    "friedman-floor": ("perfect4", "strong8", METHODS, SCORE),
    "normality-rejected": ("meanrank6", "null7", METHODS, ALL_METRICS),
    "normality-not-rejected": ("null7", "meanrank6", METHODS, ALL_METRICS),
    "skewed": ("meanrank6", "null7", METHODS, ALL_METRICS),
    "normality-not-computable": ("same6", "meanrank6", METHODS, ALL_METRICS),
    "parametric-not-reported": ("meanrank6", "param8", METHODS, ALL_METRICS),
    "parametric-not-computable": ("additive8", "meanrank6", METHODS, ALL_METRICS),
    "parametric-reported": ("param8", "meanrank6", METHODS, ALL_METRICS),
    "outliers": ("meanrank6", "strong8", METHODS, ALL_METRICS),
    "alpha-same": ("strong8", "alpha7", METHODS, SCORE),
    "alpha-depends": ("alpha7", "strong8", METHODS, SCORE),
    "alpha-best-changes": ("alpha7", "strong8", METHODS, SCORE),
    "order-note": ("chi2exact6", "alleq6", METHODS, STUDY),
    "order-confounded": ("shared6", "alleq6", METHODS, STUDY),
    "order-complete": ("alleq6", "meanrank6", METHODS, STUDY),
    "order-balanced": ("meanrank6", "alleq6", METHODS, STUDY),
    "order-partial": ("pairtied6", "alleq6", METHODS, STUDY),
    "position-effect": ("position6", "alleq6", METHODS, ALL_METRICS),
    "position-no-effect": ("alleq6", "position6", METHODS, ALL_METRICS),
}


# --------------------------------------------------------------------------------------------
# completeness
# --------------------------------------------------------------------------------------------
def test_every_rule_has_its_two_rows():
    assert set(TABLE) == set(RULES), (set(RULES) - set(TABLE), set(TABLE) - set(RULES))
    assert set(CONDITIONS) == set(RULES)
    for rule, (present, absent, methods, metrics) in TABLE.items():
        assert present in DATA and absent in DATA and present != absent, rule
        assert methods and metrics, rule


def _is_say(node) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id == "_say")


def test_every_sentence_comes_from_a_registered_rule():
    # parse the module: every sentence put into a list of sentences (out.append / insert /
    # extend, out = [...], out += [...], return [...]) is a _say(rule, ...) call with a
    # registered rule, and every registered rule is said somewhere
    tree = ast.parse(inspect.getsource(statements))
    said, loose = [], []
    for node in ast.walk(tree):
        items = []
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "out"):
            if node.func.attr == "append":
                items = node.args
            elif node.func.attr == "insert":
                items = node.args[1:]
            elif node.func.attr == "extend":
                arg = node.args[0]
                items = arg.elts if isinstance(arg, ast.List | ast.Tuple) else [arg.elt] \
                    if isinstance(arg, ast.ListComp | ast.GeneratorExp) else []
        elif isinstance(node, ast.Return) and isinstance(node.value, ast.List):
            items = node.value.elts
        elif (isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign)
              and isinstance(getattr(node, "target", None) or node.targets[0], ast.Name)
              and (getattr(node, "target", None) or node.targets[0]).id == "out"
              and node.value is not None):
            v = node.value
            items = v.elts if isinstance(v, ast.List) else [v.elt] if isinstance(
                v, ast.ListComp) else []
        for item in items:
            (said if _is_say(item) else loose).append(item)
    assert not loose, [ast.unparse(x)[:80] for x in loose]
    ids = [x.args[0].value for x in said]
    assert all(isinstance(x.args[0], ast.Constant) for x in said)
    assert set(ids) == set(RULES), (set(RULES) - set(ids), set(ids) - set(RULES))


def test_sentences_are_strings_that_name_their_rule():
    import json
    import pickle

    s = _sentences("strong8", "conover")
    assert all(isinstance(x, str) and x.rule in RULES for x in s)
    assert json.loads(json.dumps(list(s))) == [str(x) for x in s]
    back = pickle.loads(pickle.dumps(s[0]))
    assert (str(back), back.rule, back.metric) == (str(s[0]), s[0].rule, s[0].metric)


# --------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rule", sorted(TABLE))
def test_row_data_have_the_condition_the_row_says(rule):
    # the data are what the row says they are, by the condition computed from the raw data
    present, absent, methods, metrics = TABLE[rule]
    cond = CONDITIONS[rule]
    for m in METHODS:
        assert cond(present, m) == (set(metrics) if m in methods else set()), (rule, m)
        assert cond(absent, m) == set(), (rule, m)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("rule", sorted(TABLE))
def test_rule_appears_exactly_where_its_condition_holds(rule, method):
    # on every dataset of the table (its own two rows and everyone else's), for every
    # metric: the sentence is there if and only if the condition holds
    present, absent, methods, metrics = TABLE[rule]
    assert _shown(present, method, rule) == (set(metrics) if method in methods else set())
    assert _shown(absent, method, rule) == set()
    for name in DATA:
        assert _shown(name, method, rule) == CONDITIONS[rule](name, method), name


def _rule_text(name, rule, metric="time"):
    return [str(x) for x in _sentences(name, "conover") if x.rule == rule and x.metric == metric]


def test_checks_not_computable_are_not_said_to_fail():
    # additive8: each participant's times are the participant's level + 0, 10, 20 s (time =
    # 100 + 2 V): Shapiro-Wilk of each condition is computable and does not reject, the
    # residuals are all 0 and every pair's difference is the same for everyone
    (said,) = _rule_text("additive8", "parametric-not-computable")
    assert "cannot be computed" in said
    assert "all residuals are 0" in said
    for pair, d in (("NA \u2212 RB", "\u221210 s"), ("NA \u2212 ASC", "\u221220 s"),
                    ("RB \u2212 ASC", "\u221210 s")):
        assert f"the {pair} differences (all 8 differences are {d}: no spread)" in said
    for word in ("fail", "reject"):
        assert word not in said
    assert _rule_text("additive8", "parametric-not-reported") == []
    (first,) = _rule_text("additive8", "normality-not-rejected")
    assert "does not reject" in first
    # a check that is computed and rejects is said to reject, and nothing is said about a
    # check that cannot be computed where every one was computed
    (rej,) = _rule_text("meanrank6", "parametric-not-reported")
    assert "rejects normality of" in rej and "cannot be computed" not in rej
    assert _rule_text("meanrank6", "parametric-not-computable") == []


def test_conditions_not_computable_say_why():
    # same6: every participant drove NA 108 s, RB 104 s, ASC 100 s
    (said,) = _rule_text("same6", "normality-not-computable")
    assert said.startswith("Shapiro-Wilk cannot be computed for time in any condition: ")
    for c, v in (("NA", 108), ("RB", 104), ("ASC", 100)):
        assert f"{c} (all 6 values are {v} s: no spread)" in said
    assert _rule_text("same6", "normality-not-rejected") == []
    assert _rule_text("same6", "normality-rejected") == []
    assert _rule_text("null7", "normality-not-computable") == []
    (pc,) = _rule_text("same6", "parametric-not-computable")
    assert "values above" not in pc      # no condition's Shapiro-Wilk to set it apart from
