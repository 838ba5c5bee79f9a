"""Power of the next study: how many participants, for which metric and test.

:func:`power` generates studies of each size ``n`` — by resampling the participants (whole
blocks) of a real study (``trials=``) or of a simulated participant pool (``pool=``), or from an
assumed effect without data (``effect=``) — runs Friedman's test (chi-square, exact,
Iman-Davenport F) and Conover's pairwise tests on each, and reports the rejection rate and the
smallest ``n`` that reaches 80% and 90% power, with how sure that answer is. With
``null=True`` the condition labels are permuted within each block, so H0 holds and the
rejection rate is the test's real size.

Exact where it can be
---------------------
A study resampled from a finite source is a draw of block types: with ``V`` distinct rank
vectors (under H0: every arrangement of the source's tie patterns) a study of ``n`` is a
composition of ``n`` into ``V`` counts, and there are ``C(n + V - 1, V - 1)`` of them. When
that is at most ``studies`` (the Monte Carlo run's first round; ``method="auto"``) every
composition is evaluated once and weighted by its exact probability (``method: "exact"`` in
the row); otherwise studies are drawn (``"monte-carlo"``). The probability of a composition
``d`` (cells ``v`` in groups ``g``: under H0 the arrangements of one tie pattern, each
equally likely; otherwise one cell per rank vector) over a source of ``B`` participants of
which ``M_g`` fall in group ``g``:

* ``source_uncertainty="none"``: multinomial, ``n!/prod d_v! prod (M_g / (B |g|))^d_v``;
* ``"bayesian-bootstrap"``: each study first draws Dirichlet(1, ..., 1) weights over the
  ``B`` participants (Rubin 1981), then ``n`` participants with those weights. Integrated over
  the weights this is the Dirichlet-multinomial (Polya) law, in closed form:
  ``n!/prod d_v! * Gamma(B)/Gamma(n + B) * prod_g Gamma(e_g + M_g)/Gamma(M_g) |g|^-e_g``
  with ``e_g`` the group's total.

Decided where it matters
------------------------
Monte Carlo studies run in chunks of ``chunk_size``; chunk ``c`` of size ``n`` draws from its
own stream ``SeedSequence(seed, spawn_key=(n, c, null))``. After the first ``studies`` studies
of a size, more are added in rounds (doubling, up to ``max_studies``) while some row's Wilson
95% interval still contains one of the targets (80%, 90%); a round depends only on the counts
of the rounds before it, so the numbers are the same in-process, on a local Dask cluster
(``workers=N``) or on an existing one (``scheduler=``), and adding a size to the sweep leaves
the other sizes' numbers unchanged. (The interval is checked after each round, at most
``log2(max_studies / studies) + 1`` times: a 95% interval per look, not for the sequence.)
Under ``null=True`` sizes are estimated from ``studies`` studies, without rounds.
``min_n`` then says how the answer is bounded: ``exact`` (the smallest size tried that surely
reaches the target, the size just below it tried and surely not), ``between`` (sizes between
the last one surely below and the first one surely above were not tried: "between 17 and
24"; power is taken to grow with n), ``at_most`` (the smallest size tried already does:
"<= 4"), ``not_reached`` (no size tried does) or ``undecided`` (the cap left an interval
around the target).

Degenerate studies
------------------
A study in which every participant ranks the conditions alike (Kendall's W = 1) has zero rank
variance: Conover's t and the Iman-Davenport F are infinite and p = 0, from the zero variance
rather than from evidence. Iman-Davenport decides such a study by its exact permutation p,
``A^(1-n)`` for ``A`` arrangements of the common rank vector (W = 1 is the most extreme
study the ranks allow). Conover's rows count those studies (``degenerate``) and give
``power_excluding_degenerate`` (such a study counted as no rejection); its ``min_n`` and the
rounds use the latter (and ``min_n`` states the answer counting them as rejections where it
differs). ``degenerate*`` is null for chi2 and exact, ``*_excluding_degenerate`` for every
test but Conover.

Caches
------
With ``cache=DIR`` every finished chunk is a small JSON file that records the hash of its
parameters and a checksum of its content; a chunk that does not verify (edited, truncated,
of other parameters, counts outside ``[0, studies]``, not whole numbers) is recomputed and
counted in the notes, never reused.
"""

from __future__ import annotations

from .common import (
    CHUNK_MEMORY,
    DEFAULT_PARTICIPANTS,
    MAX_COMPOSITIONS,
    MAX_PARTICIPANTS,
    MAX_POOL_DRAWS,
    MAX_POOL_SIZE,
    MAX_STUDIES,
    MAX_WORK,
    METHODS,
    METRIC_NAMES,
    POOL_UNCERTAINTY,
    SOURCE_UNCERTAINTY,
    TARGETS,
    TESTS,
    wilson_interval,
)
from .effect import Effect
from .entry import power
from .minimum import _planning_power as _planning_power
from .minimum import format_min_n
from .montecarlo import run_chunk as run_chunk
from .notes import _mc_pvalue_sizes as _mc_pvalue_sizes
from .result import PowerResult
from .text import format_power
from .text import format_text as format_text

__all__ = ["power", "PowerResult", "Effect", "wilson_interval", "TESTS", "METRIC_NAMES",
           "DEFAULT_PARTICIPANTS", "TARGETS", "SOURCE_UNCERTAINTY", "METHODS",
           "MAX_PARTICIPANTS", "MAX_STUDIES", "MAX_WORK", "CHUNK_MEMORY", "MAX_POOL_SIZE",
           "MAX_COMPOSITIONS", "format_min_n", "POOL_UNCERTAINTY", "MAX_POOL_DRAWS",
           "format_power"]
