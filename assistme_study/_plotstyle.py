"""One look for every figure: a seaborn theme, a colour-blind-safe palette, PNG + SVG output.

Imported by the plotting functions of ``solver``, ``control`` and ``report`` (matplotlib and
seaborn are imported inside the functions, so importing this module costs nothing).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["theme", "palette", "driver_colour", "axes", "new_figure", "save_figure", "tight",
           "PNG_DPI", "DRIVER_ORDER"]

#: Resolution of every PNG the toolkit writes.
PNG_DPI = 200
#: Fixed salt for the SVG element ids: the same figure gives the same bytes.
SVG_HASHSALT = "assistme_study"
#: Drivers in the order their colours are assigned (one colour per driver in every figure).
DRIVER_ORDER = ("expert", "naughty", "blind")


def palette(n: int = 8) -> list:
    """The colour-blind-safe palette (seaborn's ``colorblind``, Okabe-Ito-like) as RGB."""
    import seaborn as sns

    return list(sns.color_palette("colorblind", n))


def driver_colour(name: str):
    """The colour of a driver model, the same in every figure."""
    pal = palette()
    idx = DRIVER_ORDER.index(name) if name in DRIVER_ORDER else 3
    return pal[idx]


def _rc() -> dict:
    import seaborn as sns
    from cycler import cycler

    rc = {**sns.axes_style("whitegrid"), **sns.plotting_context("paper", font_scale=1.15)}
    rc.update({
        "axes.prop_cycle": cycler(color=palette()),
        "image.cmap": "viridis",
        "figure.dpi": 100,
        "savefig.dpi": PNG_DPI,
        "svg.hashsalt": SVG_HASHSALT,
        "svg.fonttype": "none",  # text stays text (searchable, small files)
        "legend.frameon": True,
        "legend.framealpha": 0.85,
        # labels come from the data: '$a$' is drawn as written, never as mathtext (which
        # would also fail on an odd number of '$')
        "text.parse_math": False,
    })
    return rc


@contextlib.contextmanager
def theme() -> Iterator[None]:
    """Apply the toolkit's theme inside the block (restores the caller's rcParams after)."""
    import matplotlib as mpl

    with mpl.rc_context(_rc()):
        yield


def new_figure(figsize=(6.0, 4.0), **kwargs):
    """A figure on its own Agg canvas: no pyplot state, nothing to close, no display needed.

    No layout engine (a constrained layout re-runs at every draw and triples the time of the
    report's multi-panel figures): :func:`save_figure` lays a figure out once, with
    ``tight_layout``, unless the caller placed the axes itself (``fig.subplots_adjust``).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def tight(fig) -> None:
    """``fig.tight_layout()`` once; its "not compatible" notice for 3-D axes is expected."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*not compatible with tight_layout.*")
        warnings.filterwarnings("ignore", message=".*Tight layout not applied.*")
        fig.tight_layout()


def axes(ax=None, *, figsize=(6.0, 4.0), projection: str | None = None):
    """``ax`` itself, or a new Axes: on a pyplot figure (shown inline in Jupyter)."""
    if ax is not None:
        if projection == "3d" and getattr(ax, "name", "") != "3d":
            from .errors import ParameterError

            raise ParameterError("ax must be a 3-D Axes (projection='3d') for kind='surface'")
        return ax
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=figsize, layout="constrained")
    return fig.add_subplot(projection=projection)


def save_figure(fig, path: str | os.PathLike, *, svg: bool = True, layout: bool = True) -> Path:
    """Write ``path`` as PNG at :data:`PNG_DPI` and, with ``svg``, the same figure as SVG
    next to it; both atomically and without dates (same figure, same bytes)."""
    import matplotlib as mpl

    from ._io import atomic_path, save_png

    path = Path(path).with_suffix(".png")
    if layout:
        tight(fig)
    with mpl.rc_context({"svg.hashsalt": SVG_HASHSALT}):
        save_png(fig, path, dpi=PNG_DPI)
        if svg:
            with atomic_path(path.with_suffix(".svg"), suffix=".svg") as tmp:
                fig.savefig(tmp, format="svg", metadata={"Date": None, "Creator": None})
    return path
