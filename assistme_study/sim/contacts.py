r"""Which part of the chair met which obstacle, and whether a sensor could have seen it.

Every contact of a simulated study is classified (column ``kind`` of ``contacts.csv``):

- ``"frontal, sensed"``: the footprint's front edge met the obstacle, and the point of contact
  lay inside a front sensor's cone, within its valid range, as seen from where the chair was
  :data:`LOOKBACK_S` seconds before (the obstacle was sensed on the approach). These are the
  contacts the 1-D certificate speaks about (see ``ASC2D``'s conditions in the report).
- ``"outside every sensor cone"``: the front (or rear) edge met an obstacle that no sensor's
  cone held on the approach (between two cones, or behind the chair while backing off).
- ``"lateral"``: a side of the footprint met the obstacle (turning or drifting into it).
- ``"at a corner"``: the point of contact is within :data:`CORNER_TOL` of a corner of the
  footprint.

The geometry: at the pose before the blocked move (the logged pose at the contact's time)
the closest pair of points between the footprint (a rectangle, :class:`~.geometry.Chair`) and
the obstacle's rectangle is computed exactly (vertex-to-edge distances both ways); the chair's
point of the pair says which part touched, the obstacle's point is the point of contact.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CONTACT_KINDS", "LOOKBACK_S", "CORNER_TOL", "classify_contact",
           "classify_contacts", "contact_kind_table"]

#: The kinds, in the order of the report's table.
CONTACT_KINDS = ("frontal, sensed", "outside every sensor cone", "lateral", "at a corner")
#: How far back (s) the approach is looked at for "sensed".
LOOKBACK_S = 0.5
#: A point of contact this close (m) to a corner of the footprint is "at a corner".
CORNER_TOL = 0.03


def _footprint(chair) -> np.ndarray:
    """Corners of the footprint in the chair frame (axle centre at 0, x forward)."""
    f, r, w = chair.front, chair.rear, chair.half_width
    return np.array([[f, w], [f, -w], [-r, -w], [-r, w]])


def _to_frame(points: np.ndarray, x: float, y: float, th: float) -> np.ndarray:
    c, s = math.cos(th), math.sin(th)
    d = points - np.array([x, y])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def _closest_on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-18), 0.0, 1.0)
    return a + t * ab


def _closest_pair(poly_a: np.ndarray, poly_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points ``(on a, on b)`` of two convex polygons that do not overlap; where
    edges are parallel (a face meets a face) the midpoints of the closest stretch."""
    cands = []
    for src, dst, flip in ((poly_a, poly_b, False), (poly_b, poly_a, True)):
        for p in src:
            for i in range(len(dst)):
                q = _closest_on_segment(p, dst[i], dst[(i + 1) % len(dst)])
                dd = float(np.hypot(*(p - q)))
                cands.append((dd, (q, p) if flip else (p, q)))
    best = min(c[0] for c in cands)
    tied = [pair for dd, pair in cands if dd <= best + 1e-9]
    return (np.mean([a for a, _ in tied], axis=0), np.mean([b for _, b in tied], axis=0))


def _sensed(point_world: np.ndarray, pose, chair) -> bool:
    """Is the point inside a front sensor's cone and valid range, seen from ``pose``?"""
    x, y, th = pose
    mounts, axes = chair.sensor_mounts()
    half = math.radians(chair.layout.beam_deg) / 2
    p = _to_frame(point_world[None, :], x, y, th)[0]
    for (mx, my), a in zip(mounts, axes, strict=True):
        dx, dy = p[0] - mx, p[1] - my
        dist = math.hypot(dx, dy)
        ang = math.atan2(dy, dx) - a
        ang = (ang + math.pi) % (2 * math.pi) - math.pi
        if abs(ang) <= half + 1e-9 and chair.layout.r_min <= dist <= chair.layout.r_max:
            return True
    return False


def classify_contact(pose, rect, chair, *, approach_pose=None) -> str:
    """The kind of one contact (module docstring).

    Parameters
    ----------
    pose : (x, y, heading)
        The chair's pose before the blocked move.
    rect : (x0, y0, x1, y1)
        The obstacle met.
    chair : Chair
    approach_pose : (x, y, heading), optional
        The pose :data:`LOOKBACK_S` before (default ``pose``).

    Examples
    --------
    >>> from assistme_study.sim.geometry import Chair
    >>> c = Chair()
    >>> classify_contact((0.0, 0.0, 0.0), (0.76, -1.0, 1.0, 1.0), c,
    ...                  approach_pose=(-0.5, 0.0, 0.0))
    'frontal, sensed'
    >>> classify_contact((0.0, 0.0, 0.0), (-0.2, 0.33, 0.2, 0.6), c)
    'lateral'
    """
    x, y, th = (float(v) for v in pose)
    x0, y0, x1, y1 = (float(v) for v in rect)
    box = _to_frame(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), x, y, th)
    foot = _footprint(chair)
    p_chair, p_obst = _closest_pair(foot, box)
    f, r, w = chair.front, chair.rear, chair.half_width
    px, py = p_chair
    near_front, near_rear = abs(px - f) <= CORNER_TOL, abs(px + r) <= CORNER_TOL
    near_side = abs(abs(py) - w) <= CORNER_TOL
    if (near_front or near_rear) and near_side:
        return "at a corner"
    if near_side and not (abs(px - f) < 1e-9 or abs(px + r) < 1e-9):
        return "lateral"
    if abs(px - f) <= abs(px + r):  # the front edge
        c, s = math.cos(th), math.sin(th)
        world = np.array([x + c * p_obst[0] - s * p_obst[1], y + s * p_obst[0] + c * p_obst[1]])
        seen_from = pose if approach_pose is None else approach_pose
        if _sensed(world, tuple(float(v) for v in seen_from), chair):
            return "frontal, sensed"
    return "outside every sensor cone"


def classify_contacts(contacts, logs, circuit, chair, dt: float):
    """``contacts`` with a ``kind`` column (a copy); ``logs`` are the per-sample logs of the
    same study (pose at each contact and :data:`LOOKBACK_S` before)."""
    out = contacts.copy()
    if len(out) == 0:
        out["kind"] = []
        return out
    names = list(circuit.rect_names)
    rects = circuit.rects
    back = int(round(LOOKBACK_S / dt))
    kinds = []
    groups = {key: g for key, g in logs.groupby(["participant", "condition"], sort=False)}
    for _, c in out.iterrows():
        g = groups[(c["participant"], c["condition"])]
        t = g["t_s"].to_numpy()
        k = int(np.argmin(np.abs(t - c["t_s"])))
        row = g.iloc[k]
        early = g.iloc[max(k - back, 0)]
        rect = rects[names.index(c["obstacle"])]
        kinds.append(classify_contact((row["x_m"], row["y_m"], row["heading_rad"]), rect,
                                      chair, approach_pose=(early["x_m"], early["y_m"],
                                                            early["heading_rad"])))
    out["kind"] = kinds
    return out


def contact_kind_table(contacts):
    """Contacts per condition and kind (counts and share of the condition's contacts)."""
    import pandas as pd

    if len(contacts) == 0 or "kind" not in contacts:
        return pd.DataFrame(columns=["condition", "kind", "contacts", "share"])
    tab = contacts.groupby(["condition", "kind"], sort=False).size().rename("contacts")
    tab = tab.reset_index()
    tot = tab.groupby("condition")["contacts"].transform("sum")
    tab["share"] = tab["contacts"] / tot
    order = {k: i for i, k in enumerate(CONTACT_KINDS)}
    return tab.sort_values(["condition", "kind"], key=lambda s: s.map(order) if s.name ==
                           "kind" else s, kind="stable").reset_index(drop=True)
