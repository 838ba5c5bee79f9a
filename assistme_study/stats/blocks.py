"""Long (tidy) data shaped for the tests: complete blocks and per-condition groups."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError
from ._common import _check_frame, _check_str

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


def block_matrix(data: pd.DataFrame, *, dv: str, within: str = "condition",
                 subject: str = "participant") -> tuple[np.ndarray, list, list, list]:
    """Complete blocks as a ``(b, k)`` array.

    Returns
    -------
    values : ndarray, shape (b, k)
    subjects : list
        Block labels kept, in order of first appearance.
    conditions : list
        Condition labels, in categorical order if ``within`` is categorical, else order seen.
    dropped : list
        Subjects dropped because some condition had no (finite) value.
    """
    import pandas as pd

    _check_frame(data, "block_matrix")
    for col, role in ((dv, "dv"), (within, "within"), (subject, "subject")):
        _check_str(col, role)
    for col in (dv, within, subject):
        if col not in data.columns:
            raise DataError(f"data: missing column '{col}'")
    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(pd.unique(col))
    subjects = data[subject].drop_duplicates().tolist()
    if data.duplicated([subject, within]).any():
        dup = data.loc[data.duplicated([subject, within], keep=False), [subject, within]]
        first = dup.iloc[0]
        raise DataError(f"data: several rows for {subject} {first[subject]!r}, {within} "
                        f"{first[within]!r}; aggregate the trials first")
    wide = data.pivot(index=subject, columns=within, values=dv)
    wide = wide.reindex(index=subjects, columns=conds)
    values = wide.to_numpy(dtype=float)
    ok = np.isfinite(values).all(axis=1)
    dropped = [s for s, keep in zip(subjects, ok, strict=True) if not keep]
    kept = [s for s, keep in zip(subjects, ok, strict=True) if keep]
    return values[ok], kept, conds, dropped


def _complete_blocks(data, dv, within, subject, test: str, min_blocks: int):
    """Complete blocks for a rank test: (values, conditions, notes); errors name the test."""
    _check_frame(data, test)
    values, _, conds, dropped = block_matrix(data, dv=dv, within=within, subject=subject)
    b, k = values.shape
    notes = []
    if dropped:
        notes.append(f"incomplete blocks dropped listwise: {', '.join(map(str, dropped))}")
    if k < 2:
        raise DataError(f"{test}: need at least 2 conditions, got {k}")
    if b < min_blocks:
        raise DataError(f"{test}: need at least {min_blocks} complete block"
                        f"{'s' if min_blocks > 1 else ''}, got {b}")
    return values, conds, notes


def _groups(data, dv, within):
    import pandas as pd

    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        conds = [c for c in col.cat.categories if (col == c).any()]
    else:
        conds = list(pd.unique(col))
    for c in conds:
        x = data.loc[col == c, dv].to_numpy(dtype=float)
        yield c, x[np.isfinite(x)]
