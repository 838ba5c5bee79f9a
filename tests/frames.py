"""Small builders of test data frames shared by the statistics tests."""

import numpy as np
import pandas as pd


def to_long(x, dv="y"):
    """A blocks x conditions array as a long table: participants 0..b-1, ordered conditions
    c0..c(k-1), the values in column ``dv``."""
    b, k = x.shape
    conds = [f"c{j}" for j in range(k)]
    return pd.DataFrame({
        "participant": np.repeat(np.arange(b), k),
        "condition": pd.Categorical(np.tile(conds, b), categories=conds, ordered=True),
        dv: x.ravel(),
    })
