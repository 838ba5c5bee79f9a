"""The parametric alternative (repeated-measures ANOVA, paired t) and its normality checks."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._common import _pow2
from .adjust import _check_p_adjust, adjust_pvalues
from .blocks import _complete_blocks
from .posthoc import PosthocResult

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


@dataclass(frozen=True)
class ParametricResult:
    """The parametric alternative: repeated-measures ANOVA (one row ``anova``: ``F, df1, df2,
    pvalue, eps, sphericity, W_spher, p_spher, p_gg, ng2, np2``; ``ng2`` the generalized eta
    squared, ``np2`` the partial eta squared) and paired t tests (``pairwise``)."""

    anova: pd.DataFrame
    pairwise: PosthocResult
    dv: str = "score"
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        return self.anova.copy()


def parametric_alternative(data: pd.DataFrame, *, dv: str = "score",
                           within: str = "condition", subject: str = "participant",
                           p_adjust: str | None = "none") -> ParametricResult:
    """Repeated-measures ANOVA (pingouin ``rm_anova``, Mauchly's sphericity and the
    Greenhouse-Geisser correction) and paired t tests (scipy ``ttest_rel``), labelled as the
    parametric alternative to Friedman and the rank post-hoc tests, never instead of them.

    Values are divided by their largest magnitude first (F, t and p are scale invariant), so
    data near the float range do not overflow. A zero residual variance (every participant
    differs from the others by a constant) makes F infinite: reported as inf with p = 0 and a
    note; a pair with constant differences likewise.
    """
    import pandas as pd
    import pingouin as pg
    from scipy import stats

    padj = _check_p_adjust(p_adjust)
    values, conds, notes = _complete_blocks(data, dv, within, subject,
                                            "parametric_alternative", 2)
    b, k = values.shape
    u = values / _pow2(float(np.max(np.abs(values))))
    resid = u - u.mean(axis=1, keepdims=True) - u.mean(axis=0, keepdims=True) + u.mean()
    df1, df2 = k - 1, (b - 1) * (k - 1)
    row = {"F": math.nan, "df1": df1, "df2": df2, "pvalue": math.nan, "eps": math.nan,
           "sphericity": None, "W_spher": math.nan, "p_spher": math.nan, "p_gg": math.nan,
           "ng2": math.nan, "np2": math.nan}
    if float(np.abs(resid).max()) <= 1e-12:
        effect = float(np.abs(u.mean(axis=0) - u.mean()).max()) > 1e-12
        row.update(F=math.inf if effect else 0.0, pvalue=0.0 if effect else 1.0)
        if effect:   # SS_error = 0: eta^2_G = SS_c / (SS_c + SS_subjects), partial = 1
            ss_c = b * float(((u.mean(axis=0) - u.mean()) ** 2).sum())
            ss_s = k * float(((u.mean(axis=1) - u.mean()) ** 2).sum())
            row.update(ng2=ss_c / (ss_c + ss_s), np2=1.0)
        notes.append("zero residual variance: the repeated-measures F is "
                     + ("inf with p = 0" if effect else "0/0, reported as 0 with p = 1"))
    else:
        long = pd.DataFrame({"s": np.repeat(np.arange(b), k), "c": np.tile(np.arange(k), b),
                             "y": u.ravel()})
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            aov = pg.rm_anova(data=long, dv="y", within="c", subject="s", correction=True,
                              detailed=False)
        r0 = aov.iloc[0].rename(lambda c: str(c).replace("-", "_"))  # pingouin < 0.6: '-'
        row.update(F=float(r0["F"]), pvalue=float(r0["p_unc"]),
                   eps=float(r0.get("eps", math.nan)), ng2=float(r0.get("ng2", math.nan)))
        # partial eta squared SS_c / (SS_c + SS_error) = F df1 / (F df1 + df2) (one factor)
        row["np2"] = row["F"] * df1 / (row["F"] * df1 + df2)
        if "sphericity" in r0.index:
            row.update(sphericity=bool(r0["sphericity"]), W_spher=float(r0["W_spher"]),
                       p_spher=float(r0["p_spher"]), p_gg=float(r0["p_GG_corr"]))
        elif k == 2:
            row.update(sphericity=True, W_spher=1.0, p_spher=1.0, p_gg=row["pvalue"])
        if row["sphericity"] is False:
            notes.append(f"Mauchly's test rejects sphericity (p = {row['p_spher']:.3g}): use "
                         f"the Greenhouse-Geisser p = {row['p_gg']:.3g} (eps = "
                         f"{row['eps']:.3g})")
    rows = []
    for i, j in zip(*np.triu_indices(k, 1), strict=True):
        d = u[:, i] - u[:, j]
        if float(np.ptp(d)) <= 1e-12 * max(float(np.abs(u).max()), 1e-300):
            t, p = (math.inf if abs(d.mean()) > 0 else 0.0), (0.0 if abs(d.mean()) > 0
                                                                 else 1.0)
            notes.append(f"{conds[i]} - {conds[j]}: constant differences, paired t reported "
                         f"as {'inf, p = 0' if p == 0 else '0, p = 1'}")
        else:
            res = stats.ttest_rel(u[:, i], u[:, j])
            t, p = float(res.statistic), float(res.pvalue)
        rows.append((conds[i], conds[j], t, p))
    p = np.array([r[3] for r in rows])
    tstat = np.array([r[2] for r in rows], dtype=float)
    if padj == "single-step":
        # Tukey's single-step idea on the paired t statistics: studentized range on n - 1 df
        q = np.sqrt(2.0) * np.abs(tstat)
        p_adj = np.where(np.isinf(q), 0.0, stats.studentized_range.sf(
            np.where(np.isinf(q), 0.0, q), k, b - 1)) if b > 1 else np.ones_like(p)
        notes.append(f"single-step for the paired t tests: studentized range with k = {k} "
                     f"on {b - 1} df (each pair keeps its own variance, so this is an "
                     f"approximation)")
    else:
        p_adj = np.asarray(adjust_pvalues(p, padj), dtype=float)
    table = pd.DataFrame({"a": [r[0] for r in rows], "b": [r[1] for r in rows],
                          "statistic": tstat, "df": b - 1, "pvalue": p,
                          "p_adj": np.minimum(p_adj, 1.0), "p_adjust": padj})
    notes.insert(0, "parametric alternative: reported beside the rank tests, not instead of "
                    "them")
    pair = PosthocResult(table=table, p_adjust=padj, dv=dv, notes=(), method="paired-t")
    return ParametricResult(anova=pd.DataFrame([row]), pairwise=pair, dv=dv,
                            notes=tuple(notes))


def parametric_checks(data: pd.DataFrame, *, dv: str = "score", within: str = "condition",
                      subject: str = "participant", alpha: float = 0.05) -> pd.DataFrame:
    r"""Shapiro-Wilk checks of what the parametric alternative assumes normal.

    The repeated-measures ANOVA assumes normal residuals
    :math:`e_{ij} = x_{ij} - \bar x_{i\cdot} - \bar x_{\cdot j} + \bar x_{\cdot\cdot}`, a paired
    t test normal paired differences; the raw values of a condition may be far from normal
    (participants differ) while these are not, and the other way round. Returns one row per
    check, ``check`` (``"rm-ANOVA residuals"`` or ``"a - b"``), ``n, W, pvalue, normal``
    (``True``/``False``, ``"not computable"`` with fewer than 3 values or no spread). The
    parametric alternative is reported when every check is ``True``
    (:func:`assistme_study.analyse`).
    """
    import pandas as pd
    from scipy import stats

    values, conds, _ = _complete_blocks(data, dv, within, subject, "parametric_checks", 1)
    b, k = values.shape
    u = values / _pow2(float(np.max(np.abs(values)))) if values.size else values
    resid = u - u.mean(axis=1, keepdims=True) - u.mean(axis=0, keepdims=True) + u.mean()
    items = [("rm-ANOVA residuals", resid.ravel())]
    for i, j in zip(*np.triu_indices(k, 1), strict=True):
        items.append((f"{conds[i]} - {conds[j]}", u[:, i] - u[:, j]))
    rows = []
    for name, x in items:
        spread = x.size > 0 and float(np.ptp(x)) > 1e-12 * max(float(np.abs(u).max()), 1e-300)
        W = p = math.nan
        if x.size >= 3 and spread:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*N > 5000.*")
                res = stats.shapiro(x)
            W, p = float(res.statistic), float(res.pvalue)
        verdict: bool | str = "not computable" if math.isnan(p) else bool(p >= alpha)
        rows.append({"check": name, "n": int(x.size), "W": W, "pvalue": p, "normal": verdict})
    return pd.DataFrame(rows, columns=["check", "n", "W", "pvalue", "normal"])
