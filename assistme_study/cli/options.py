"""Option types and the parsing of option text that several commands share."""

from __future__ import annotations

import math

import click

_P_ADJUST = ("none", "holm", "bonferroni", "fdr_bh", "single-step")


class _OutOfRange(click.BadParameter):
    """``--rate must be a number in [1, 1000] (Hz), got inf``: the option and its real range."""

    def format_message(self) -> str:
        name = self.param.opts[0] if self.param is not None and self.param.opts else "value"
        return f"{name} {self.message}"


class _Number(click.ParamType):
    """A number in a stated interval (finite always); the error names the interval.

    ``lo``/``hi`` are the bounds (None: unbounded), ``open_lo``/``open_hi`` exclude them;
    ``integer`` takes whole numbers only. The interval is the library's own for the option.
    """

    def __init__(self, lo=None, hi=None, *, open_lo=False, open_hi=False, integer=False,
                 unit=""):
        self.lo, self.hi, self.open_lo, self.open_hi = lo, hi, open_lo, open_hi
        self.integer, self.unit = integer, unit
        self.name = "integer" if integer else "float"

    def range(self) -> str:
        def show(x):
            return str(x) if isinstance(x, int) else f"{x:g}"

        what = "a whole number" if self.integer else "a number"
        if self.lo is not None and self.hi is not None:
            text = (f"{what} in {'(' if self.open_lo else '['}{show(self.lo)}, "
                    f"{show(self.hi)}{')' if self.open_hi else ']'}")
        elif self.lo is not None:
            text = f"{'a finite ' + what[2:] if not self.integer else what} " \
                   f"{'>' if self.open_lo else '>='} {show(self.lo)}"
        else:
            text = f"a finite {what[2:]}"
        return f"{text}{f' ({self.unit})' if self.unit else ''}"

    def convert(self, value, param, ctx):
        if isinstance(value, int | float) and not isinstance(value, bool):
            x = value
        else:
            text = str(value).strip()
            try:
                x = int(text) if self.integer else float(text)
            except ValueError:
                x = None
        ok = x is not None and math.isfinite(x)
        if ok and self.lo is not None:
            ok = x > self.lo if self.open_lo else x >= self.lo
        if ok and self.hi is not None:
            ok = x < self.hi if self.open_hi else x <= self.hi
        if not ok:
            raise _OutOfRange(f"must be {self.range()}, got {value}", ctx=ctx, param=param)
        return x


def _floats(text: str, name: str) -> list[float]:
    from ..errors import ParameterError

    parts = text.split(",")
    if len(parts) > 1 and any(not x.strip() for x in parts):
        raise ParameterError(f"{name} must be comma-separated numbers, got {text!r} (an empty "
                             f"item)")
    try:
        return [float(x) for x in parts if x.strip()]
    except ValueError:
        raise ParameterError(f"{name} must be comma-separated numbers, got {text!r}") from None


#: The options that describe a study's analysis; ``analyse`` and ``report`` share them.
_STUDY_OPTIONS = [
    click.option("--alpha", default="5", show_default=True,
                 help="Seconds added per collision in s = t + alpha*c."),
    click.option("--metric", type=click.Choice(["score", "time", "collisions", "all"]),
                 default="all", show_default=True),
    click.option("--p-adjust", "p_adjust", type=click.Choice(_P_ADJUST), default="none",
                 show_default=True, help="Multiple-comparison adjustment of the pairwise tests."),
    click.option("--strict", is_flag=True,
                 help="Make incomplete blocks and unfinished trials (completed = 0) an "
                      "error instead of dropping them with a note."),
    click.option("--aggregate", default=None,
                 help="Combine several trials per participant x condition: mean, median, sum, "
                      "min, max, first, last; or time=mean,collisions=sum."),
    click.option("--conditions", default=None,
                 help="Comma-separated condition order, e.g. NA,RB,ASC (default: order seen)."),
    click.option("--outliers", "outlier_rule", type=click.Choice(["tukey", "quantile"]),
                 default="tukey", show_default=True, help="Boxplot fences for outliers."),
    click.option("--sensitivity", default="0,5,10", show_default=True,
                 help="Alphas of the sensitivity table (text/markdown output and --out), or "
                      "'auto': every interval of alpha between the exact break points where "
                      "some participant's ranking changes (also in --format json)."),
    click.option("--seed", default="0", show_default=True,
                 help="Seed (integer >= 0) of Monte Carlo steps: permutation p-values of "
                      "large designs, sign flips above n = 20."),
    click.option("--posthoc", type=click.Choice(["conover", "wilcoxon-exact", "sign-flip"]),
                 default="conover", show_default=True,
                 help="Pairwise test: Conover's t on Friedman ranks, the exact Wilcoxon "
                      "signed-rank test, or the exact paired sign-flip permutation test."),
]


def study_options(fn):
    """Add the study options (``_STUDY_OPTIONS``) to a command."""
    for option in reversed(_STUDY_OPTIONS):
        fn = option(fn)
    return fn


def _parse_study(alpha: str, aggregate: str | None, conditions: str | None,
                 sensitivity: str) -> tuple[float, object, list[str] | None, list[float] | str]:
    """Turn the study options' text into (alpha, aggregate, conditions, sensitivity alphas);
    the last is the string ``"auto"`` for ``--sensitivity auto``."""
    from ..errors import ParameterError

    try:
        a = float(alpha)
    except ValueError:
        raise ParameterError(f"alpha must be a number >= 0, got {alpha!r}") from None
    if not (math.isfinite(a) and a >= 0):  # the text as given: 1e400 is not "inf"
        raise ParameterError(f"alpha must be a finite number >= 0, got {str(alpha).strip()}")
    agg = aggregate
    if aggregate and "=" in aggregate:
        agg = {}
        for part in aggregate.split(","):
            key, _, how = part.partition("=")
            key = {"time": "time_s"}.get(key.strip(), key.strip())
            if key in agg:
                raise ParameterError(f"--aggregate gives {key} twice ({aggregate!r}); give "
                                     f"one rule per column")
            agg[key] = how.strip()
    conds = [c.strip() for c in conditions.split(",")] if conditions else None
    if sensitivity.strip().lower() == "auto":
        return a, agg, conds, "auto"
    from ..analysis import MAX_SENSITIVITY_ALPHAS

    if sensitivity.count(",") >= MAX_SENSITIVITY_ALPHAS:
        raise ParameterError(f"--sensitivity: at most {MAX_SENSITIVITY_ALPHAS} alphas (each "
                             f"is a whole analysis), got {sensitivity.count(',') + 1:,}")
    alphas = _floats(sensitivity, "--sensitivity")
    if not alphas:
        raise ParameterError(f"--sensitivity needs at least one alpha, got {sensitivity!r}")
    for x in alphas:
        if not (math.isfinite(x) and x >= 0):
            raise ParameterError(f"--sensitivity: values must be finite numbers >= 0, "
                                 f"got {x:g} in {sensitivity!r}")
    return a, agg, conds, alphas


def _parse_seed(text) -> int:
    """``--seed``: an integer >= 0 (validated once, whichever path uses it)."""
    from ..errors import ParameterError

    try:
        value = int(str(text).strip())
    except ValueError:
        raise ParameterError(f"seed must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {text!r}")
    return value
