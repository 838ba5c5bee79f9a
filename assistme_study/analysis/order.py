"""Order effects: the presentation order's design and Friedman's test of position."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..scoring import DEFAULT_ALPHA, METRICS
from ..stats import (
    FriedmanResult,
    friedman,
)
from .checks import _check_trials

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from ..ingest import TrialTable


@dataclass(frozen=True)
class OrderEffects:
    """Presentation order of the conditions and its effect (:func:`order_effects`).

    Attributes
    ----------
    source : str
        Where the order came from (``"order column"`` or ``"logs"``: the trials' order in
        each participant's log file).
    sequences : dict
        Participant -> the conditions in the order driven.
    design : str
        ``"complete"`` (every one of the k! orders used equally often), ``"balanced"`` (each
        condition equally often in each position, not every order), ``"confounded"`` (every
        participant drove the same order: condition and position coincide) or ``"partial"``.
    counts : DataFrame
        Condition x position counts (``condition, position_1 .. position_k``).
    friedman : dict
        Metric -> :class:`~assistme_study.stats.FriedmanResult` of the *position* (1st,
        2nd, ... drive) as the within factor, participants as blocks.
    position_means : dict
        Metric -> mean per position.
    notes : tuple of str
    """

    source: str
    sequences: Mapping[str, tuple[str, ...]]
    design: str
    counts: pd.DataFrame
    friedman: Mapping[str, FriedmanResult]
    position_means: Mapping[str, tuple[float, ...]]
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """One row per metric: Friedman's test of position."""
        import pandas as pd

        rows = []
        for metric, f in self.friedman.items():
            row = {"metric": metric, "statistic": f.statistic, "df": f.df, "pvalue": f.pvalue,
                   "exact_pvalue": f.exact_pvalue, "kendall_w": f.kendall_w, "n": f.n}
            for i, m in enumerate(self.position_means[metric], start=1):
                row[f"mean_position_{i}"] = m
            rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "design": self.design,
                "sequences": {p: list(s) for p, s in self.sequences.items()},
                "position_counts": self.counts.to_dict(orient="records"),
                "friedman": self.to_frame().to_dict(orient="records"),
                "notes": list(self.notes)}


def _positions_from_column(trials: TrialTable) -> tuple[dict, str | None]:
    """participant -> {condition: position} from the ``order`` column, or a reason why not.

    A value is either the trial's position (a number: 1, 2, 3 or session numbers, ranked
    within the participant) or the participant's whole sequence of conditions
    (``"NA ASC RB"``, separated by spaces, commas, semicolons, '>' or '-')."""
    import re

    t = trials.trials
    if "order" not in t.columns or t["order"].isna().all():
        return {}, None
    canon = {c.casefold(): c for c in trials.conditions}
    pos: dict[str, dict[str, float]] = {}
    for p, c, o in zip(t["participant"], t["condition"].astype(str), t["order"], strict=True):
        if o is None or (isinstance(o, float) and math.isnan(o)) or str(o) in ("", "<NA>"):
            return {}, f"participant {p}, condition {c} has no order value"
        text = str(o).strip()
        try:
            value = float(text)
        except ValueError:
            seq = [canon.get(x.casefold()) for x in re.split(r"[\s,;>\-]+", text) if x]
            if c not in seq or None in seq:
                return {}, (f"participant {p}: order {text!r} is neither a position nor a "
                            f"sequence of the conditions")
            value = float(seq.index(c) + 1)
        if c in pos.setdefault(str(p), {}):
            return {}, (f"participant {p} has several trials of {c}: the order effect needs "
                        f"one trial per participant and condition")
        pos[str(p)][c] = value
    return pos, "order column"


def _positions_from_logs(trials: TrialTable) -> tuple[dict, str | None]:
    """participant -> {condition: position}: the order of the trials in the participant's log
    file (only when each participant's trials are all in one log file)."""
    t = trials.trials
    logs = {src for src, fmt in zip(trials.sources, trials.formats, strict=False)
            if fmt == "log"}
    if not logs or len(logs) != len(trials.sources):
        return {}, None
    pos: dict[str, dict[str, float]] = {}
    files: dict[str, set] = {}
    for p, c, src in zip(t["participant"], t["condition"].astype(str), t["source"],
                         strict=True):
        files.setdefault(str(p), set()).add(str(src).rsplit(":", 1)[0])
        d = pos.setdefault(str(p), {})
        if c in d:
            return {}, (f"participant {p} has several trials of {c}: the order effect needs "
                        f"one trial per participant and condition")
        d[c] = float(len(d) + 1)
    if any(len(f) > 1 for f in files.values()):
        return {}, ("a participant's trials are spread over several log files, whose order "
                    "is not the order of driving")
    return pos, "logs"


def order_effects(trials: TrialTable, *, scores: pd.DataFrame | None = None,
                  metrics: Sequence[str] = METRICS, alpha: float = DEFAULT_ALPHA,
                  participants: Sequence[str] | None = None, seed: int | None = 0,
                  ) -> OrderEffects | None:
    """The presentation order's design and Friedman's test of position, per metric.

    The order comes from the trials' ``order`` column (a position per trial, or each
    participant's sequence of conditions) or, for trial logs, from the order of the trials
    in each participant's log file. Returns None when the data carry no order, and an
    :class:`OrderEffects` whose ``notes`` say why no test ran when the order is unusable
    (several trials per cell, a participant's positions not a permutation).

    The *design* is computed from the sequences: ``complete`` counterbalancing (every one
    of the k! orders used equally often), ``balanced`` (each condition equally often at
    each position), ``confounded`` (one order for everyone: a learning or fatigue effect
    and a condition effect cannot be told apart) or ``partial``. Friedman's test of
    position treats the k positions as the within factor and the participants as blocks:
    a small p says the drives differ by when they were driven.
    """
    import numpy as np
    import pandas as pd

    trials = _check_trials(trials, "order_effects")
    pos, source = _positions_from_column(trials)
    if source is None and not pos:
        pos, source = _positions_from_logs(trials)
    if source is None:
        return None
    conds = list(trials.conditions)
    k = len(conds)
    keep = list(participants) if participants is not None else list(trials.participants)
    notes: list[str] = []
    if not pos:         # order present but unusable: source holds the reason
        return OrderEffects(source="order column", sequences={}, design="unknown",
                            counts=pd.DataFrame(), friedman={}, position_means={},
                            notes=(f"presentation order not used: {source}",))
    seqs: dict[str, tuple[str, ...]] = {}
    for p in keep:
        d = pos.get(str(p), {})
        if set(d) != set(conds):
            continue
        vals = list(d.values())
        if len(set(vals)) != k:
            notes.append(f"participant {p}: two conditions share a position; left out of "
                         f"the order analysis")
            continue
        seqs[str(p)] = tuple(sorted(d, key=d.get))
    if not seqs:
        return OrderEffects(source=source, sequences={}, design="unknown",
                            counts=pd.DataFrame(), friedman={}, position_means={},
                            notes=(*notes, "no participant has a usable order of all "
                                           "conditions"))
    n = len(seqs)
    counts = np.zeros((k, k), dtype=int)
    for s in seqs.values():
        for i, c in enumerate(s):
            counts[conds.index(c), i] += 1
    used = pd.Series([" ".join(s) for s in seqs.values()]).value_counts()
    if len(used) == 1:
        design = "confounded"
    elif len(used) == math.factorial(k) and used.min() == used.max():
        design = "complete"
    elif (counts == counts[0, 0]).all():
        design = "balanced"
    else:
        design = "partial"
    table = pd.DataFrame(counts, columns=[f"position_{i + 1}" for i in range(k)])
    table.insert(0, "condition", conds)
    if scores is None:
        from ..scoring import score_table

        scores = score_table(trials, alpha).rename(columns={"time_s": "time"})
    tests, means = {}, {}
    rows = []
    for p, s in seqs.items():
        for i, c in enumerate(s):
            rows.append((p, c, i + 1))
    posframe = pd.DataFrame(rows, columns=["participant", "condition", "position"])
    sc = scores.assign(participant=scores["participant"].astype(str),
                       condition=scores["condition"].astype(str))
    merged = posframe.merge(sc, on=["participant", "condition"], how="left")
    merged["position"] = pd.Categorical(merged["position"], categories=list(range(1, k + 1)),
                                        ordered=True)
    for metric in metrics:
        if metric not in merged.columns or n < 1:
            continue
        sub = merged[["participant", "position", metric]]
        tests[metric] = friedman(sub, dv=metric, within="position", seed=seed)
        means[metric] = tuple(float(v) for v in sub.groupby("position", observed=False)[metric]
                              .mean().to_numpy())
    return OrderEffects(source=source, sequences=seqs, design=design, counts=table,
                        friedman=tests, position_means=means, notes=tuple(notes))
