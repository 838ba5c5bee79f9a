"""The outcome of a calibration: moments, parameters, statements, files."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .moments import _MOMENT_WORDS, moment_texts
from .poolfile import pool_toml

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


@dataclass(frozen=True)
class CalibrationResult:
    """The outcome of :func:`calibrate_pool`.

    Attributes
    ----------
    pool : Pool
        The fitted pool (its ``calibration`` table holds the fit and its uncertainty).
    moments : pandas.DataFrame
        One row per condition x moment (and per within-participant difference of mean times,
        ``A-B``): ``role`` (calibration or prediction), ``observed`` with the study's own 95 %
        interval ``study_lo, study_hi`` (t, chi-square for the SD, exact Poisson for the
        collision rate), ``simulated`` (at the fit, ``simulated`` participants), ``lo, hi``
        (95 % range of the simulated studies of the observed size, over the fit's
        uncertainty), ``observed_in_simulated_range`` and ``simulated_in_study_interval``.
    parameters : pandas.DataFrame
        One row per fitted parameter: estimate, bootstrap sd (fitting scale), 95 % interval.
    draws : numpy.ndarray
        ``(bootstrap, 3)`` parameter draws (natural scale).
    observed : pandas.DataFrame
        The study's trials used (participant, condition, time_s, collisions, completed).
    predicted : dict
        Condition -> ``(bootstrap, 3)`` moments of the simulated studies (for the figure).
    settings : dict
    notes : tuple of str
    """

    pool: Any
    moments: pd.DataFrame
    parameters: pd.DataFrame
    draws: np.ndarray = field(repr=False)
    observed: pd.DataFrame = field(repr=False)
    predicted: dict = field(repr=False)
    settings: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_frame(self) -> pd.DataFrame:
        """The moments table (a copy)."""
        return self.moments.copy()

    def statements(self) -> list[str]:
        """Sentences about the validation, each computed from :attr:`moments` by a rule:
        for every predicted row, whether the simulated value falls inside the study's own
        95 % interval, and whether the study's value falls inside the simulated range."""
        out = []
        m = self.moments
        for r in m[m["role"] == "prediction"].itertuples(index=False):
            if r.simulated_in_study_interval is None:
                continue
            from ..._text import fixed

            what = _MOMENT_WORDS.get(r.moment, r.moment)
            verdict = "inside" if r.simulated_in_study_interval else "outside"
            sim, lo, hi = moment_texts(r.moment, r.simulated, r.study_lo, r.study_hi)
            places = len(sim.partition(".")[2])
            out.append(f"{r.condition} {what}: the simulator predicts {sim}, "
                       f"{verdict} the study's 95% interval [{lo}, {hi}] (observed "
                       f"{fixed(r.observed, places)}; simulated studies of "
                       f"{r.participants}: {fixed(r.lo, places)} to {fixed(r.hi, places)}).")
        return out

    def calibration_csv(self) -> str:
        return self.moments.to_csv(index=False, lineterminator="\n", float_format="%.6g")

    def pool_toml(self) -> str:
        return pool_toml(self.pool)

    def figure(self):
        """Observed per-participant values against the simulated studies' 95 % ranges."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        conds = self.settings["conditions_all"]
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
        for ax, col, k, label in ((axes[0], "time_s", 0, "completion time (s)"),
                                  (axes[1], "collisions", 2, "collisions per trial")):
            for i, c in enumerate(conds):
                pred = self.predicted[c][:, k]
                lo, hi = np.percentile(pred, [2.5, 97.5])
                role = "calibration" if c in self.settings["conditions"] else "prediction"
                ax.plot([i, i], [lo, hi], color="0.55" if role == "prediction" else "0.2",
                        lw=6, alpha=0.5, solid_capstyle="butt")
                obs = self.observed.loc[self.observed["condition"] == c, col].to_numpy(float)
                ax.scatter(np.full(obs.size, i) + np.linspace(-0.12, 0.12, obs.size), obs,
                           s=18, color="C0", zorder=3)
                ax.scatter([i], [obs.mean()], marker="_", s=300, color="C3", zorder=4)
            fitted = self.settings["conditions"]
            ax.set_xticks(range(len(conds)),
                          [f"{c}\n({'fit' if c in fitted else 'predicted'})" for c in conds])
            ax.set_ylabel(label)
        axes[0].set_title("study (dots: participants, red: mean) vs\nsimulated studies of "
                          f"{self.settings['participants']} (bars: 95% of study means)",
                          fontsize=9)
        fig.tight_layout()
        return fig

    def write(self, out) -> list[str]:
        """Write ``pool.toml``, ``calibration.csv`` and ``calibration.png`` into ``out``, all
        or nothing (:func:`assistme_study._io.output_dir`)."""
        import matplotlib.pyplot as plt

        from ..._io import output_dir

        toml_text = self.pool_toml()
        csv_text = self.calibration_csv()
        fig = self.figure()
        try:
            with output_dir(out, kind="calibrate",
                            inputs=list(self.settings.get("sources", ()))) as stage:
                (stage / "pool.toml").write_text(toml_text, encoding="utf-8")
                (stage / "calibration.csv").write_text(csv_text, encoding="utf-8")
                fig.savefig(stage / "calibration.png", dpi=110,
                            metadata={"Software": None})
        finally:
            plt.close(fig)
        return ["pool.toml", "calibration.csv", "calibration.png"]
