"""Durbin-Conover pairwise comparisons after Friedman's test, and their result type."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .adjust import _check_p_adjust, adjust_pvalues
from .blocks import _complete_blocks
from .ranks import _rank_rows

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def conover_arrays(values: np.ndarray) -> dict[str, np.ndarray]:
    r"""Vectorised Conover pairwise statistics on ``(..., b, k)`` complete blocks.

    .. math::
        t_{ij} = \frac{|R_i - R_j|}{\sqrt{2\,(b\sum\sum r^2 - \sum_j R_j^2)/((b-1)(k-1))}},
        \qquad df = (b-1)(k-1)

    Returns ``statistic`` and two-sided ``pvalue`` (shape ``(..., k(k-1)/2)``, pairs in
    ``itertools.combinations`` order), ``df`` and ``degenerate`` (zero denominator: every
    block ranks identically). Degenerate pairs whose rank sums differ get ``inf`` / p 0;
    pairs tied in every block get 0 / p 1. No warning is emitted.
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    b, k = values.shape[-2:]
    r2 = _rank_rows(values)
    R2 = r2.sum(axis=-2).astype(float)
    den4 = (b * (r2**2).sum(axis=(-2, -1)) - (R2**2).sum(axis=-1)).astype(float)  # 16/4 x
    df = (b - 1) * (k - 1)
    i, j = np.triu_indices(k, 1)
    diff = np.abs(R2[..., i] - R2[..., j]) / 2.0                      # |R_i - R_j|
    degenerate = den4 == 0
    scale = np.sqrt(2.0 * (den4 / 4.0) / max(df, 1))                   # undoubled A1, R
    safe = np.where(degenerate, 1.0, scale)[..., None]
    t = np.where(degenerate[..., None], np.where(diff > 0, np.inf, 0.0), diff / safe)
    p = np.where(np.isinf(t), 0.0, 2.0 * stats.t.sf(np.where(np.isinf(t), 0.0, t), max(df, 1)))
    return {"statistic": t, "pvalue": p, "df": df, "degenerate": degenerate}


def _conover_degenerate_notes(t: np.ndarray) -> list[str]:
    """Notes for a zero Conover denominator, from the case that occurred."""
    t = np.asarray(t, dtype=float)
    if not np.isinf(t).any():
        return ["every block's observations are tied: the rank variance is zero and every "
                "pairwise statistic is reported as 0 with p = 1 (no evidence of a difference)"]
    tied = "; pairs tied in every block: 0 and p = 1" if (t == 0).any() else ""
    return ["degenerate: every participant ranks the conditions identically, so the rank "
            "variance in the denominator is zero; the statistic is reported as inf and p = 0"
            f"{tied}. Such a 'p < .001' follows from the zero variance, not from the amount "
            "of data"]


@dataclass(frozen=True)
class PosthocResult:
    """Pairwise comparisons as a tidy table ``a, b, statistic, df, pvalue, p_adj, p_adjust``."""

    table: pd.DataFrame
    p_adjust: str
    dv: str = "score"
    notes: tuple[str, ...] = ()
    method: str = "conover"

    def to_frame(self) -> pd.DataFrame:
        return self.table.copy()

    def matrix(self, column: str = "p_adj") -> pd.DataFrame:
        """Square symmetric view of one column (diagonal: 1 for p-values, 0 otherwise)."""
        import pandas as pd

        labels = list(dict.fromkeys([*self.table["a"], *self.table["b"]]))
        diag = 1.0 if column in ("pvalue", "p_adj") else 0.0
        m = pd.DataFrame(diag, index=labels, columns=labels, dtype=float)
        for a, b, v in zip(self.table["a"], self.table["b"], self.table[column], strict=True):
            m.loc[a, b] = m.loc[b, a] = v
        return m

    def _repr_html_(self) -> str:  # pragma: no cover
        notes = "".join(f"<li>{n}</li>" for n in self.notes)
        return self.table.to_html(index=False) + (f"<ul>{notes}</ul>" if notes else "")


def durbin_conover(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                   subject: str = "participant", p_adjust: str | None = "none") -> PosthocResult:
    """Durbin-Conover all-pairs comparisons after Friedman's test (complete blocks).

    The Conover (1999) t test on Friedman rank sums — what jamovi's "Durbin-Conover"
    pairwise comparisons, PMCMRplus' ``frdAllPairsConoverTest``/``durbinAllPairsTest`` and
    scikit-posthocs' ``posthoc_conover_friedman`` compute for complete blocks.

    Parameters
    ----------
    p_adjust : {'none', 'holm', 'bonferroni', 'fdr_bh', 'single-step'}, default 'none'
        'none' as jamovi. Step-wise methods as ``statsmodels.stats.multitest.multipletests``;
        'single-step' with the studentized range (infinite df) on sqrt(2)*t.

    Notes
    -----
    When every participant ranks the conditions identically the denominator is zero. The
    statistic is then reported as ``inf`` with p = 0 and the result's notes say that the
    test is degenerate: its "p < .001" reflects a zero rank variance, not the strength of
    evidence. With 4 participants and 3 conditions the exact permutation p-value of the
    omnibus test is 6/1296 = 0.0046 at best.

    Examples
    --------
    >>> import assistme_study as am
    >>> s = am.score_table(am.load_trials("data/paper_trials_long.csv"), alpha=5)
    >>> am.durbin_conover(s, dv="score").table[["a", "b", "statistic", "pvalue"]].to_numpy()
    array([['NA', 'RB', inf, 0.0],
           ['NA', 'ASC', inf, 0.0],
           ['RB', 'ASC', inf, 0.0]], dtype=object)
    """
    import pandas as pd

    method = _check_p_adjust(p_adjust)
    values, conds, notes = _complete_blocks(data, dv, within, subject, "durbin_conover", 2)
    b, k = values.shape
    out = conover_arrays(values)
    t, p = out["statistic"], out["pvalue"]
    if bool(out["degenerate"]):
        notes.extend(_conover_degenerate_notes(t))
    p_adj = adjust_pvalues(p, method, statistic=t, k=k)
    i, j = np.triu_indices(k, 1)
    table = pd.DataFrame({
        "a": [conds[x] for x in i], "b": [conds[y] for y in j],
        "statistic": t.astype(float), "df": int(out["df"]), "pvalue": p.astype(float),
        "p_adj": np.asarray(p_adj, dtype=float), "p_adjust": method,
    })
    return PosthocResult(table=table, p_adjust=method, dv=dv, notes=tuple(notes))
