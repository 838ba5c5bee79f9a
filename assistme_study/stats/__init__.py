"""Descriptives, normality checks, Friedman's test and Durbin-Conover pairwise comparisons.

All functions take long (tidy) data with keyword-only role names, as pingouin does::

    friedman(data, dv="score", within="condition", subject="participant")

Only complete blocks enter the rank tests (a participant without a value for some condition is
dropped listwise and named in ``notes``). Ties get average ranks, and every statistic is the
tie-corrected one. The degenerate cases are handled explicitly and explained in ``notes``
rather than leaking ``NaN`` or a ``RuntimeWarning``:

* every block ranks the conditions identically (Kendall's W = 1): the Iman-Davenport F and
  the Conover statistics have a zero denominator; they are reported as ``inf`` with p = 0;
* every observation of a block tied: Friedman's chi-square is 0/0; it is reported as 0 with
  p = 1 (no evidence of any difference);
* Shapiro-Wilk with n < 3 or zero range, skewness with n < 3 or zero variance: "not computable".

The kernels :func:`friedman_arrays` and :func:`conover_arrays` work on ``(..., b, k)`` arrays so
that Monte Carlo power analysis can run thousands of simulated studies in one call.

The package, bottom up (an arrow only points down; no module imports the package itself):

* :mod:`.ranks` -- :func:`resolve_ties` and the doubled within-block ranks every rank test
  uses; :mod:`._common` -- argument checks and exact power-of-two scaling;
* :mod:`.blocks` -- long data to complete ``(b, k)`` blocks;
* :mod:`.adjust` -- p-value adjustment (one family, or a batch of families);
* :mod:`.descriptives`, :mod:`.normality_test` -- descriptives and the parametric assumption;
* :mod:`.friedman_test` -- Friedman's test, its exact p-value and Kendall's W interval;
* :mod:`.posthoc` -- Durbin-Conover; :mod:`.paired` -- exact signed-rank and sign-flip tests;
  :mod:`.effects` -- Hodges-Lehmann and the other paired effect sizes;
* :mod:`.parametric` -- the repeated-measures ANOVA and paired t tests beside them;
* :mod:`.batch` -- Friedman and Conover for a whole batch of studies, on the same ranks
  (imported on use: ``from assistme_study.stats import batch``).
"""

from __future__ import annotations

from ._common import check_seed
from .adjust import P_ADJUST
from .adjust import adjust_pvalues as adjust_pvalues
from .blocks import block_matrix
from .descriptives import describe, tukey_hinges
from .effects import HL_EXACT_TIES_MAX_N as HL_EXACT_TIES_MAX_N
from .effects import EffectsResult, hodges_lehmann, paired_effects
from .effects import _walsh_order_stats as _walsh_order_stats  # (tests)
from .friedman_test import W_CAP_LEVEL as W_CAP_LEVEL
from .friedman_test import (
    FriedmanResult,
    exact_friedman_pvalue,
    friedman,
    friedman_arrays,
    kendall_w_interval,
    kendall_w_upper_bound,
)
from .friedman_test import (  # (tests)
    _w_interval_from_statistic as _w_interval_from_statistic,
)
from .normality_test import SHAPIRO_MAX_N as SHAPIRO_MAX_N
from .normality_test import NormalityResult, normality
from .paired import POSTHOC, paired_posthoc, sign_flip_pvalue, signed_rank_null
from .paired import SIGN_FLIP_EXACT_MAX_N as SIGN_FLIP_EXACT_MAX_N
from .parametric import ParametricResult, parametric_alternative, parametric_checks
from .posthoc import PosthocResult, conover_arrays, durbin_conover
from .ranks import TIE_RTOL, resolve_ties

__all__ = [
    "describe",
    "normality",
    "friedman",
    "durbin_conover",
    "friedman_arrays",
    "conover_arrays",
    "exact_friedman_pvalue",
    "tukey_hinges",
    "block_matrix",
    "FriedmanResult",
    "NormalityResult",
    "PosthocResult",
    "P_ADJUST",
    "POSTHOC",
    "TIE_RTOL",
    "resolve_ties",
    "check_seed",
    "kendall_w_interval",
    "kendall_w_upper_bound",
    "hodges_lehmann",
    "signed_rank_null",
    "sign_flip_pvalue",
    "paired_effects",
    "paired_posthoc",
    "parametric_alternative",
    "parametric_checks",
    "EffectsResult",
    "ParametricResult",
]
