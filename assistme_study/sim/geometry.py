"""The chair's footprint and sensor mounting, and the geometry the simulator runs on: rays
cast against rectangles (the sensors) and footprints overlapping rectangles (contacts)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.twod import SensorLayout

__all__ = ["Chair", "ray_cast", "footprint_overlap"]


@dataclass(frozen=True)
class Chair:
    """The chair's footprint and sensor mounting, relative to the drive-axle centre.

    Defaults: a mid-size rear-wheel-drive power chair, 1.05 m long (0.30 m behind the axle,
    0.75 m in front, footrests included) and 0.65 m wide (0.55 m between the drive wheels plus
    the tyres); the three front sensors on the front edge, 0.25 m apart. ``sensor_y``
    (m, to the left) places the sensors across the front edge explicitly, one per sensor of
    ``layout`` (default: ``sensor_spacing`` times the axis angle / 45 degrees, clipped to one
    spacing).
    """

    rear: float = 0.30
    front: float = 0.75
    half_width: float = 0.325
    sensor_spacing: float = 0.25
    layout: SensorLayout = SensorLayout()
    sensor_y: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.sensor_y is not None:
            y = tuple(float(t) for t in self.sensor_y)
            if len(y) != self.layout.n_sensors or not all(
                    math.isfinite(t) and abs(t) <= self.half_width for t in y):
                from ..errors import ParameterError

                raise ParameterError(f"sensor_y must give one offset within the half width "
                                     f"{self.half_width} m per sensor "
                                     f"({self.layout.n_sensors}), got {self.sensor_y!r}")
            object.__setattr__(self, "sensor_y", y)

    def footprint(self):
        """The footprint and sensor mounting as the certified 2-D law takes them
        (:class:`~assistme_study.control.twod.Footprint`)."""
        from ..control.twod import Footprint

        pos, _ = self.sensor_mounts()
        return Footprint(front=self.front, rear=self.rear, half_width=self.half_width,
                         sensor_y=tuple(float(y) for y in pos[:, 1]),
                         sensor_x=float(pos[0, 0]))

    def sensor_mounts(self) -> tuple[np.ndarray, np.ndarray]:
        """Sensor positions ``(n, 2)`` in the chair frame and their axis angles (rad)."""
        a = np.deg2rad(np.asarray(self.layout.angles_deg))
        if self.sensor_y is not None:
            return np.column_stack([np.full(a.size, self.front), self.sensor_y]), a
        y = np.clip(np.asarray(self.layout.angles_deg) / 45.0, -1, 1) * self.sensor_spacing
        pos = np.column_stack([np.full(a.size, self.front), y])
        return pos, a


def _split_rects(rects: np.ndarray, size) -> tuple[np.ndarray, np.ndarray]:
    """The rectangles strictly inside the arena (the walls are handled in closed form)."""
    w, h = size
    inside = (rects[:, 0] >= 0) & (rects[:, 1] >= 0) & (rects[:, 2] <= w) & (rects[:, 3] <= h)
    return rects[inside], np.flatnonzero(inside)


def ray_cast(ox, oy, dx, dy, rects: np.ndarray, *, arena=None) -> np.ndarray:
    """Distance along each ray ``(o, d)`` (unit ``d``) to the nearest rectangle; inf if none.

    ``ox, oy, dx, dy`` broadcast to one shape ``(...)``; ``rects`` is ``(m, 4)`` (slab
    method). With ``arena = (width, height)`` the rays start inside that box and its walls
    count as well (the distance to the box's boundary, in closed form).
    """
    tiny = 1e-12
    dx = np.where(np.abs(dx) < tiny, tiny, dx)
    dy = np.where(np.abs(dy) < tiny, tiny, dy)
    ix = 1.0 / dx
    iy = 1.0 / dy
    out = None
    if arena is not None:
        tw = np.where(dx > 0, (arena[0] - ox) * ix, -ox * ix)
        th = np.where(dy > 0, (arena[1] - oy) * iy, -oy * iy)
        out = np.maximum(np.minimum(tw, th), 0.0)
    if rects.shape[0]:
        # in single precision (sub-micrometre here), the rectangles along the first axis:
        # NumPy's reductions over a short last axis cost ten times more than the arithmetic
        f = np.float32
        r = np.asarray(rects, dtype=f).T.reshape((4, -1) + (1,) * np.ndim(ix))
        ix = ix.astype(f)
        iy = iy.astype(f)
        ox = np.asarray(ox, dtype=f)
        oy = np.asarray(oy, dtype=f)
        tx1 = (r[0] - ox) * ix
        tx2 = (r[2] - ox) * ix
        ty1 = (r[1] - oy) * iy
        ty2 = (r[3] - oy) * iy
        t_in = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
        t_out = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
        t = np.where((t_out >= t_in) & (t_out > 0), np.maximum(t_in, 0.0), np.inf)
        t = t.min(axis=0).astype(float)
        out = t if out is None else np.minimum(out, t)
    return out if out is not None else np.full(np.shape(ox), np.inf)


def footprint_overlap(x, y, th, chair: Chair, rects: np.ndarray) -> np.ndarray:
    """Boolean ``(n, m)``: does the footprint at axle pose ``(x, y, th)`` overlap rectangle j.

    A separating-axis test of two rectangles (the footprint and the obstacle): they overlap
    unless one of the four axes (the obstacle's two, the footprint's two) separates them.
    """
    th = np.asarray(th, dtype=float)
    return _overlap_t(np.asarray(x, dtype=float), np.asarray(y, dtype=float), th, chair,
                      _rect_columns(rects)).T


def _rect_columns(rects: np.ndarray) -> tuple[np.ndarray, ...]:
    """Half sizes and centres of ``rects`` as ``(m, 1)`` columns (for :func:`_overlap_t`)."""
    rects = np.asarray(rects, dtype=float)
    return (0.5 * (rects[:, 2] - rects[:, 0])[:, None], 0.5 * (rects[:, 3] - rects[:, 1])[:, None],
            0.5 * (rects[:, 0] + rects[:, 2])[:, None], 0.5 * (rects[:, 1] + rects[:, 3])[:, None])


def _overlap_t(x, y, th, chair: Chair, cols) -> np.ndarray:
    """:func:`footprint_overlap` transposed, ``(m, n)``, the rectangles as :func:`_rect_columns`
    (the same separating-axis test; rectangles first, so that reductions over them are fast)."""
    c, s = np.cos(th), np.sin(th)
    hl = 0.5 * (chair.front + chair.rear)
    off = 0.5 * (chair.front - chair.rear)
    hw = chair.half_width
    bx, by, mx, my = cols
    dx = mx - (x + off * c)
    dy = my - (y + off * s)
    ac, as_ = np.abs(c), np.abs(s)
    sep = (np.abs(dx) >= bx + (hl * ac + hw * as_))
    sep |= (np.abs(dy) >= by + (hl * as_ + hw * ac))
    sep |= (np.abs(dx * c + dy * s) >= hl + bx * ac + by * as_)
    sep |= (np.abs(-dx * s + dy * c) >= hw + bx * as_ + by * ac)
    return ~sep
