r"""Circuits: the arena, its rectangular obstacles and the route the participants drive.

A circuit file is TOML (read with the standard library's :mod:`tomllib`) or JSON with the same
keys. Coordinates are metres in the floor plane, ``x`` from the start towards the goal, ``y``
across, origin at the arena's lower-left corner; headings in degrees, counter-clockwise from
``+x``.

.. code-block:: toml

    name = "study"
    round_trips = 4                 # start -> goal -> home, this many times
    [arena]
    size = [7.6, 3.6]               # free floor (m); its four walls are obstacles
    [start]
    pose = [0.9, 1.8, 0.0]          # x, y (m), heading (deg) of the axle centre
    [[obstacle]]                    # any number of axis-aligned rectangles
    name = "box1"
    rect = [2.15, 0.95, 2.65, 1.45] # x0, y0, x1, y1 (m)
    [route]
    outbound = [[1.6, 1.8], ...]    # waypoints; the last one is the pick point (goal)
    inbound = [[4.8, 2.25], ...]    # waypoints; the last one is the place point (home)
    [goal]
    radius = 0.15                   # a stop is reached within this distance (m)
    [home]
    radius = 0.15

Validation names the file, the key and, for TOML, the line (the parser's line for a syntax
error; the line where the key is written for a bad value): one :class:`~assistme_study.errors.
DataError` line such as ``study.toml:31: key 'obstacle[2].rect': expected x0 < x1 and y0 < y1,
got [3.0, 1.0, 2.0, 1.5]``.

Shipped circuits: ``study`` (the paper's task, see ``data/study.toml`` for every dimension and
its reason) and ``corridor`` (a corridor with staggered obstacles).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import DataError

__all__ = ["Circuit", "load_circuit", "check_fits", "SHIPPED_CIRCUITS", "WALL_THICKNESS"]

#: Names of the circuits shipped with the package (``assistme_study/sim/data/<name>.toml``).
SHIPPED_CIRCUITS = ("study", "corridor")
#: Thickness of the arena's walls (m): they are rectangles just outside the free floor.
WALL_THICKNESS = 0.2

#: Most round trips a circuit may ask for (the study circuit has 4).
MAX_ROUND_TRIPS = 100
#: Largest |start heading| accepted (degrees): one turn either way.
MAX_HEADING_DEG = 360.0
#: Longest name (circuit, obstacle, pool, kind) accepted: a name is a label, not a document.
MAX_NAME = 200
#: Deepest nesting of tables and arrays in a circuit or pool file (the documented keys need 3).
MAX_DEPTH = 16
#: Largest circuit or pool file (bytes); the shipped ones are a few KB.
MAX_DOC_BYTES = 2**20
_TOP_KEYS = {"name", "description", "round_trips", "arena", "start", "obstacle", "route",
             "goal", "home"}


@dataclass(frozen=True)
class Circuit:
    """A validated circuit.

    Attributes
    ----------
    name, description : str
    size : tuple of float
        Free floor (width along x, height along y), m.
    start : tuple of float
        Start pose ``(x, y, heading_rad)`` of the axle centre.
    obstacles : tuple of (name, (x0, y0, x1, y1))
        The rectangles inside the arena (the walls are added by :attr:`rects`).
    outbound, inbound : tuple of (x, y)
        Waypoints; the last outbound one is the goal (pick), the last inbound one home (place).
    goal_radius, home_radius : float
    round_trips : int
    source : str
        Where it was read from.
    """

    name: str
    description: str
    size: tuple[float, float]
    start: tuple[float, float, float]
    obstacles: tuple[tuple[str, tuple[float, float, float, float]], ...]
    outbound: tuple[tuple[float, float], ...]
    inbound: tuple[tuple[float, float], ...]
    goal_radius: float
    home_radius: float
    round_trips: int
    source: str = "<memory>"

    @property
    def rects(self) -> np.ndarray:
        """All obstacle rectangles, walls included, shape ``(n, 4)`` as ``x0, y0, x1, y1``."""
        w, h = self.size
        t = WALL_THICKNESS
        walls = [(-t, -t, 0.0, h + t), (w, -t, w + t, h + t), (0.0, -t, w, 0.0),
                 (0.0, h, w, h + t)]
        return np.array(walls + [r for _, r in self.obstacles], dtype=float)

    @property
    def rect_names(self) -> tuple[str, ...]:
        return ("wall_left", "wall_right", "wall_bottom", "wall_top",
                *(n for n, _ in self.obstacles))

    def route(self) -> tuple[np.ndarray, np.ndarray]:
        """Waypoints of the whole task and their stop kind (0 pass, 1 pick, 2 place)."""
        pts: list[tuple[float, float]] = []
        kind: list[int] = []
        for _ in range(self.round_trips):
            for leg, stop in ((self.outbound, 1), (self.inbound, 2)):
                pts.extend(leg)
                kind.extend([0] * (len(leg) - 1) + [stop])
        return np.array(pts, dtype=float), np.array(kind, dtype=np.int8)

    def route_length(self) -> float:
        """Length of the polyline start -> waypoints (m), turns on the spot not counted."""
        pts, _ = self.route()
        p = np.vstack([np.array(self.start[:2])[None, :], pts])
        return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))

    def to_dict(self) -> dict:
        return {
            "name": self.name, "description": self.description,
            "round_trips": self.round_trips, "arena": {"size": list(self.size)},
            "start": {"pose": [self.start[0], self.start[1], math.degrees(self.start[2])]},
            "obstacle": [{"name": n, "rect": list(r)} for n, r in self.obstacles],
            "route": {"outbound": [list(p) for p in self.outbound],
                      "inbound": [list(p) for p in self.inbound]},
            "goal": {"radius": self.goal_radius}, "home": {"radius": self.home_radius},
        }


# --------------------------------------------------------------------------------------------
# reading and validation
# --------------------------------------------------------------------------------------------
class _Where:
    """Finds the line of a key in the source text (TOML only), for error messages."""

    def __init__(self, path: str, text: str | None):
        self.path = path
        self.lines = text.splitlines() if text is not None else None

    def line(self, key: str) -> int | None:
        if self.lines is None:
            return None
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?(?:\.(\w+))?", key)
        if not m:
            return None
        table, index, leaf = m.group(1), m.group(2), m.group(3)
        start = 0
        if index is not None:  # the index-th [[table]] header
            hits = [i for i, ln in enumerate(self.lines)
                    if re.match(rf"\s*\[\[\s*{table}\s*\]\]", ln)]
            if int(index) >= len(hits):
                return None
            start, name = hits[int(index)], leaf
        elif leaf is not None:
            hits = [i for i, ln in enumerate(self.lines) if re.match(rf"\s*\[\s*{table}\s*\]", ln)]
            if not hits:
                return None
            start, name = hits[0], leaf
        else:
            name = table
        if name is None:
            return start + 1
        for i in range(start, len(self.lines)):
            if i > start and re.match(r"\s*\[", self.lines[i]) and (leaf or index):
                break
            if re.match(rf"\s*{name}\s*=", self.lines[i]):
                return i + 1
        return start + 1 if (leaf or index) else None

    def error(self, key: str, msg: str) -> DataError:
        ln = self.line(key)
        loc = f"{self.path}:{ln}" if ln else self.path
        return DataError(f"{loc}: key '{key}': {msg}")


def _depth(doc) -> int:
    """Deepest nesting of lists and tables in a parsed document (iteratively: no recursion)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if d > MAX_DEPTH:
            break
        items = node.values() if isinstance(node, dict) else node
        stack.extend((v, d + 1) for v in items if isinstance(v, dict | list))
    return deepest


def _read_doc(path: str, kind: str = "circuit") -> tuple[dict, str | None]:
    """Parse a TOML or JSON file (by extension; ``.json`` is JSON, anything else TOML).

    ``kind`` (``"circuit"`` or ``"pool"``) names the file in the message about a file over
    :data:`MAX_DOC_BYTES`. Tables and arrays nested deeper than :data:`MAX_DEPTH` are refused
    (one line), before the parser or a message's ``repr`` could run out of stack."""
    doc, text = _parse_doc(path, kind)
    if _depth(doc) > MAX_DEPTH:
        raise DataError(f"{path}: tables or arrays nested more than {MAX_DEPTH} deep; no key "
                        f"of a circuit or pool file needs that")
    return doc, text


def _parse_doc(path: str, kind: str = "circuit") -> tuple[dict, str | None]:
    from .._io import read_input

    # one circuit (one pool) is one file: splitting it is no way out, unlike a trial file
    raw = read_input(path, MAX_DOC_BYTES, f"{kind} file",
                     advice=f"a {kind} is one file and a few KB hold one (the shipped "
                            f"{kind}s are under 8 KB): is this the right file?")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if path.lower().endswith(".json"):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DataError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
        except RecursionError:
            raise DataError(f"{path}: arrays or objects nested too deeply to read (more than "
                            f"{MAX_DEPTH} levels are refused anyway)") from None
        if not isinstance(doc, dict):
            raise DataError(f"{path}: expected a JSON object at the top level")
        return doc, None
    import tomllib

    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise DataError(f"{path}: arrays or tables nested too deeply to read (more than "
                        f"{MAX_DEPTH} levels are refused anyway)") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        if m:
            msg = msg[: m.start()].strip()
            raise DataError(f"{path}:{m.group(1)}: invalid TOML: {msg} "
                            f"(column {m.group(2)})") from None
        raise DataError(f"{path}: invalid TOML: {msg}") from None
    return doc, text


def _brief(value) -> str:
    """``repr`` of a value from a file, cut short (a message is one line)."""
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:77]}..."


def _number(w: _Where, key: str, value, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise w.error(key, f"expected a number, got {_brief(value)}")
    if positive and value <= 0:
        raise w.error(key, f"expected a number > 0, got {_brief(value)}")
    return float(value)


def _vector(w: _Where, key: str, value, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise w.error(key, f"expected a list of {n} numbers, got {_brief(value)}")
    return tuple(_number(w, key, v) for v in value)


def _table(w: _Where, doc: dict, key: str, *, required: bool = True) -> dict:
    t = doc.get(key)
    if t is None:
        if required:
            raise w.error(key, "missing")
        return {}
    if not isinstance(t, dict):
        raise w.error(key, f"expected a table, got {_brief(t)}")
    return t


def _inside(size, x, y) -> bool:
    return 0.0 <= x <= size[0] and 0.0 <= y <= size[1]


def _name_and_description(w: _Where, doc: dict, default: str) -> tuple[str, str]:
    """A circuit's or pool's ``name`` (``default`` if not given) and ``description``."""
    name = doc.get("name", default)
    if not isinstance(name, str) or not name or len(name) > MAX_NAME:
        raise w.error("name", f"expected a non-empty string of at most {MAX_NAME} characters, "
                              f"got {_brief(name)}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise w.error("description", f"expected a string, got {_brief(desc)}")
    return name, desc


def _obstacles(w: _Where, doc: dict, size, sx: float, sy: float) -> list:
    """The ``[[obstacle]]`` rectangles, each inside the arena and clear of the start:
    ``[(name, (x0, y0, x1, y1)), ...]``."""
    obstacles = []
    obs = doc.get("obstacle", [])
    if not isinstance(obs, list):
        raise w.error("obstacle", "expected an array of tables ([[obstacle]])")
    for i, o in enumerate(obs):
        key = f"obstacle[{i}]"
        if not isinstance(o, dict):
            raise w.error(key, f"expected a table, got {_brief(o)}")
        extra = sorted(set(o) - {"name", "rect"})
        if extra:
            raise w.error(f"{key}.{extra[0]}", "unknown key (expected name, rect)")
        r = _vector(w, f"{key}.rect", o.get("rect"), 4)
        if not (r[0] < r[2] and r[1] < r[3]):
            raise w.error(f"{key}.rect", f"expected x0 < x1 and y0 < y1, got {list(r)}")
        if not (_inside(size, r[0], r[1]) and _inside(size, r[2], r[3])):
            raise w.error(f"{key}.rect", f"rectangle {list(r)} is not inside the arena "
                                         f"{list(size)}")
        if r[0] <= sx <= r[2] and r[1] <= sy <= r[3]:
            raise w.error(f"{key}.rect", f"the start ({sx}, {sy}) lies inside this obstacle")
        oname = o.get("name", f"obstacle{i + 1}")
        if not isinstance(oname, str) or not oname or len(oname) > MAX_NAME:
            raise w.error(f"{key}.name", f"expected a non-empty string of at most {MAX_NAME} "
                                         f"characters, got {_brief(oname)}")
        obstacles.append((oname, r))
    return obstacles


def _route(w: _Where, doc: dict, size, obstacles) -> dict:
    """The ``[route]`` legs (outbound, inbound), their waypoints inside the arena and
    outside every obstacle."""
    route = _table(w, doc, "route")
    legs = {}
    for leg in ("outbound", "inbound"):
        pts = route.get(leg)
        key = f"route.{leg}"
        if not isinstance(pts, list) or not pts:
            raise w.error(key, f"expected a non-empty list of [x, y] waypoints, got {_brief(pts)}")
        out = []
        for p in pts:
            x, y = _vector(w, key, p, 2)
            if not _inside(size, x, y):
                raise w.error(key, f"waypoint [{x}, {y}] lies outside the arena {list(size)}")
            for oname, r in obstacles:
                if r[0] <= x <= r[2] and r[1] <= y <= r[3]:
                    raise w.error(key, f"waypoint [{x}, {y}] lies inside obstacle '{oname}'")
            out.append((x, y))
        legs[leg] = tuple(out)
    return legs


def circuit_from_dict(doc: dict, *, source: str = "<dict>", text: str | None = None) -> Circuit:
    """Validate a parsed circuit document (see the module docstring for the keys)."""
    w = _Where(source, text)
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise w.error(unknown[0], f"unknown key (expected one of {', '.join(sorted(_TOP_KEYS))})")
    name, desc = _name_and_description(w, doc, Path(source).stem)
    trips = doc.get("round_trips", 4)
    if isinstance(trips, int) and not isinstance(trips, bool) and trips > MAX_ROUND_TRIPS:
        raise w.error("round_trips", f"expected at most {MAX_ROUND_TRIPS}, got {_brief(trips)}")
    if isinstance(trips, bool) or not isinstance(trips, int) or trips < 1:
        raise w.error("round_trips", f"expected an integer >= 1, got {_brief(trips)}")
    arena = _table(w, doc, "arena")
    size = _vector(w, "arena.size", arena.get("size"), 2)
    if min(size) <= 0:
        raise w.error("arena.size", f"expected positive sizes, got {list(size)}")
    start_t = _table(w, doc, "start")
    sx, sy, sh = _vector(w, "start.pose", start_t.get("pose"), 3)
    if abs(sh) > MAX_HEADING_DEG:
        raise w.error("start.pose", f"heading {sh:g} deg must be in [-{MAX_HEADING_DEG:g}, "
                                    f"{MAX_HEADING_DEG:g}]")
    if not _inside(size, sx, sy):
        raise w.error("start.pose", f"start ({sx}, {sy}) lies outside the arena {list(size)}")
    obstacles = _obstacles(w, doc, size, sx, sy)
    legs = _route(w, doc, size, obstacles)
    radii = {}
    for zone in ("goal", "home"):
        t = _table(w, doc, zone, required=False)
        extra = sorted(set(t) - {"radius"})
        if extra:
            raise w.error(f"{zone}.{extra[0]}", "unknown key (expected radius)")
        radii[zone] = _number(w, f"{zone}.radius", t.get("radius", 0.15), positive=True)
    return Circuit(name=name, description=desc, size=(size[0], size[1]),
                   start=(sx, sy, math.radians(sh)), obstacles=tuple(obstacles),
                   outbound=legs["outbound"], inbound=legs["inbound"],
                   goal_radius=radii["goal"], home_radius=radii["home"], round_trips=trips,
                   source=source)


def _footprint(x: float, y: float, heading: float, rear: float, front: float,
               half_width: float) -> np.ndarray:
    """Corners ``(4, 2)`` of the chair's footprint at a pose (axle centre, heading in rad)."""
    c, s = math.cos(heading), math.sin(heading)
    local = np.array([(-rear, -half_width), (front, -half_width), (front, half_width),
                      (-rear, half_width)])
    return np.column_stack([x + c * local[:, 0] - s * local[:, 1],
                            y + s * local[:, 0] + c * local[:, 1]])


def _overlaps(corners: np.ndarray, rect) -> bool:
    """Does the convex polygon ``corners`` overlap the axis-aligned ``rect`` (interiors)?
    Separating-axis test on the rectangle's axes and the polygon's edge normals."""
    box = np.array([(rect[0], rect[1]), (rect[2], rect[1]), (rect[2], rect[3]),
                    (rect[0], rect[3])])
    edges = np.diff(np.vstack([corners, corners[:1]]), axis=0)
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0]), *(np.array([-e[1], e[0]])
                                                          for e in edges[:2])]
    for a in axes:
        p, q = corners @ a, box @ a
        if min(p.max(), q.max()) - max(p.min(), q.min()) <= 1e-9 * max(1.0, float(abs(a).sum())):
            return False
    return True


def check_fits(circuit: Circuit, *, rear: float, front: float, half_width: float) -> None:
    """Refuse a circuit the chair does not fit: an arena smaller than the chair, or a start
    pose where the chair's footprint (``rear``/``front`` of the axle, ``half_width``) crosses
    a wall or an obstacle; or one with nothing to drive: a goal or home radius that reaches
    the other stop (or the goal's that reaches the start). One
    :class:`~assistme_study.errors.DataError` naming the key.
    """
    text = None
    src = circuit.source
    if os.path.isfile(src) and not src.lower().endswith(".json"):
        with contextlib.suppress(OSError, UnicodeDecodeError):
            text = Path(src).read_text(encoding="utf-8-sig")
    w = _Where(src, text)
    length, width = rear + front, 2 * half_width
    size = circuit.size
    if min(size) < width or max(size) < length:
        raise w.error("arena.size", f"the arena {list(size)} is smaller than the chair "
                                    f"({length:g} m x {width:g} m)")
    corners = _footprint(*circuit.start, rear, front, half_width)
    eps = 1e-9
    if (corners[:, 0].min() < -eps or corners[:, 1].min() < -eps
            or corners[:, 0].max() > size[0] + eps or corners[:, 1].max() > size[1] + eps):
        raise w.error("start.pose", f"the chair ({length:g} m x {width:g} m) at the start "
                                    f"pose crosses a wall of the arena {list(size)}")
    for name, r in circuit.obstacles:
        if _overlaps(corners, r):
            raise w.error("start.pose", f"the chair ({length:g} m x {width:g} m) at the start "
                                        f"pose overlaps obstacle '{name}'")
    goal, home = circuit.outbound[-1], circuit.inbound[-1]
    apart = math.hypot(goal[0] - home[0], goal[1] - home[1])
    sx, sy = circuit.start[:2]
    for zone, far, what in (("goal", apart, "home"), ("home", apart, "the goal"),
                            ("goal", math.hypot(goal[0] - sx, goal[1] - sy), "the start")):
        radius = getattr(circuit, f"{zone}_radius")
        if radius >= far:  # a stop reached where the leg to it starts: nothing is driven
            raise w.error(f"{zone}.radius", f"{radius:g} m reaches {what} ({far:.3g} m from "
                                            f"the {zone}): the stop would be reached without "
                                            f"driving to it")


def _shipped(kind: str, name: str) -> str:
    return str(resources.files("assistme_study.sim").joinpath("data", f"{name}.toml"))


def load_circuit(circuit: str | os.PathLike | Circuit = "study") -> Circuit:
    """A shipped circuit by name (``"study"``, ``"corridor"``) or a circuit file.

    Parameters
    ----------
    circuit : str, path or Circuit
        A name from :data:`SHIPPED_CIRCUITS`, or a ``.toml`` / ``.json`` file.

    Raises
    ------
    DataError
        An unreadable or invalid file (one line naming the file, the key and the line).

    Examples
    --------
    >>> c = load_circuit("study")
    >>> c.name, c.round_trips, len(c.obstacles), c.size
    ('study', 4, 5, (7.6, 3.6))
    """
    if isinstance(circuit, Circuit):
        return circuit
    if not isinstance(circuit, str | os.PathLike):
        from ..errors import ParameterError

        raise ParameterError(f"circuit must be a circuit name ({', '.join(SHIPPED_CIRCUITS)}), "
                             f"a circuit file or a Circuit, got {type(circuit).__name__}")
    path = os.fspath(circuit)
    if path in SHIPPED_CIRCUITS:
        path = _shipped("circuit", path)
    elif not os.path.exists(path):
        raise DataError(f"{path}: no such circuit file (shipped circuits: "
                        f"{', '.join(SHIPPED_CIRCUITS)})")
    doc, text = _read_doc(path, "circuit")
    return circuit_from_dict(doc, source=path, text=text)
