"""Tick-by-tick traces of an insertion: a recorder (a ``run_insertion`` observer) writing JSONL, and a reader.

File layout (JSON Lines, UTF-8; gzip-compressed when the name ends in ``.gz``):

- line 1, the header: ``{"format": "autoinsert-trace", "version": 1, ...}`` with
  the tree (every node: id, name, class, kind, parent, children, memory,
  parameters, blackboard keys; :mod:`.describe`), the tree parameters, the
  plate and receptacle geometry for drawing, and ``meta`` (what was run);
- one line per tick, with only what changed since the line before (a key
  left out keeps its previous value):

  ====  =====================================================================
  k     tick index (0, 1, 2, ... with no gaps)
  t     time of the tick's arm sample [s] (simulated time in simulation)
  s     ``{node id: status}`` of the nodes whose status changed (R running,
        S success, F failure, I invalid); the first tick lists every node
  v     ids of the nodes ticked this tick (left out when the same as before)
  w     measured wrench, one reading, tool axes about the tool origin
        [Fx Fy Fz N, Mx My Mz N m]
  wa    the averaged wrench the skills read (blackboard ``wrench_tool``)
  f     averaged contact force magnitude [N] (blackboard ``force_n``)
  tp    the arm's tool position, base frame [x y z m]; tr its rotation
        (rotation vector [rad]: axis times angle), written apart because it
        changes less often
  b     believed receptacle pose, base frame (blackboard ``belief``)
  cmd   last commanded tool position, base frame (blackboard ``command``;
        null: none yet) and cmr its rotation
  ph    phase text; fm failure mode; ok [sensor_ok, workspace_ok]
  c     contact estimate (blackboard ``contact``): kind, p (point, plate
        frame m), F (force, plate axes N), face; null when there is none
  x     true plate position in the receptacle frame [m] and xr its rotation
        (simulation only)
  fl    arm faults reported with the sample
  ====  =====================================================================

- last line, the closing record: ``{"end": {...}}`` with the outcome.

Floats are rounded to what matters (1 µm, 1 µrad, 0.01 N, 0.001 N m, 0.1 ms).
A file without its closing line, or with a broken line, is read up to
where it breaks: :func:`read_trace` says which line and why, and returns
the ticks before it.
"""

from __future__ import annotations

import datetime as _dt
import functools
import gzip
import io
import json
import math
import os
import zlib
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import IO, Any, Callable, Iterator

import numpy as np
import py_trees
from py_trees.common import Status

from ..skills.context import KEYS, NAMESPACE
from .describe import describe_tree, preorder

__all__ = ["FORMAT", "VERSION", "TraceRecorder", "Trace", "TraceError", "read_trace", "pose_vec", "pose_mat",
           "geometry_of", "STATUS_LETTERS", "tick_pose"]

FORMAT = "autoinsert-trace"
VERSION = 1
STATUS_LETTERS = {Status.RUNNING: "R", Status.SUCCESS: "S", Status.FAILURE: "F", Status.INVALID: "I"}
_LETTERS = frozenset("RSFI")

Truth = Callable[[], "np.ndarray | None"]

_VEC6_KEYS = ("w", "wa", "b")
_VEC3_KEYS = ("tp", "tr", "cmd", "cmr", "x", "xr")
_NULLABLE = ("b", "cmd", "cmr", "tp", "tr", "x", "xr")
#: the largest component [N, Nm] of an averaged wrench (``wa``) the reader takes: the replay squares it and
#: divides by it to find the line of action, which must not overflow
_WRENCH_MAX = 1e12
_CARRIED = ("w", "wa", "f", "tp", "tr", "b", "cmd", "cmr", "ph", "fm", "ok", "c", "x", "xr", "fl", "v")


# -- poses -------------------------------------------------------------------------------------
def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of the rotation matrix ``R``."""
    cos = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    angle = math.acos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return w / 2.0
    if math.pi - angle < 1e-6:  # near a half turn: the axis from the symmetric part
        M = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.maximum(np.diag(M), 0.0))
        i = int(np.argmax(axis))
        axis = M[:, i] / math.sqrt(max(M[i, i], 1e-300))
        return axis / np.linalg.norm(axis) * angle
    return w * (angle / (2.0 * math.sin(angle)))


def pose_vec(T: Any) -> list[float]:
    """A 4x4 pose as ``[x, y, z, rx, ry, rz]`` (translation, rotation vector)."""
    T = np.asarray(T, dtype=float)
    return [*T[:3, 3].tolist(), *_rotvec(T[:3, :3]).tolist()]


def pose_mat(v: Any) -> np.ndarray:
    """The 4x4 pose of ``[x, y, z, rx, ry, rz]`` (inverse of :func:`pose_vec`)."""
    v = np.asarray(v, dtype=float)
    w = v[3:6]
    angle = float(np.linalg.norm(w))
    T = np.eye(4)
    if angle > 1e-12:
        k = w / angle
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        T[:3, :3] = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)
    T[:3, 3] = v[:3]
    return T


def _num(x: Any, nd: int) -> float | None:
    x = float(x)
    if not math.isfinite(x):
        return None
    r = round(x, nd)
    return 0.0 if r == 0 else r  # no "-0.0"


def _vec(v: Any, nds: tuple[int, ...]) -> list[float | None]:
    """``v`` rounded to ``nds`` decimals (per element; the last repeats), non-finite as None, no -0.0."""
    a = np.asarray(v, dtype=float).ravel()
    scale = 10.0 ** np.resize(np.asarray(nds, dtype=float), a.shape)
    r = np.round(a * scale) / scale + 0.0
    if np.isfinite(r).all():
        return r.tolist()
    return [float(x) if math.isfinite(x) else None for x in r.tolist()]


_WRENCH_ND = (2, 2, 2, 3, 3, 3)
_POSE_ND = (6,)
_POSE_CACHE_SIZE = 8


@functools.lru_cache(maxsize=_POSE_CACHE_SIZE)
def _pose_cached(raw: bytes) -> tuple[float | None, ...]:
    return tuple(_vec(pose_vec(np.frombuffer(raw, dtype=float).reshape(4, 4)), _POSE_ND))


def _pose(T: Any) -> list[float | None] | None:
    """A 4x4 pose as a rounded 6-vector (None if it is not one); repeated poses (belief) come from a cache."""
    if T is None:
        return None
    a = np.ascontiguousarray(T, dtype=float)
    if a.shape != (4, 4):
        return None
    return list(_pose_cached(a.tobytes()))


def _plain(v: Any) -> Any:
    """JSON-able form of a blackboard value (numbers, text, arrays, dataclasses)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _num(v, 6)
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    return str(v)


def _contact(c: Any) -> dict[str, Any] | None:
    """The parts of a contact estimate the replay draws (kind, point, force, face, why)."""
    if hasattr(c, "computed"):  # the sensing handler's lazy view: recorded only when a skill asked for it
        c = c.computed()
    if c is None:
        return None
    d = c.as_dict() if hasattr(c, "as_dict") else (asdict(c) if is_dataclass(c) else None)
    if not isinstance(d, dict):
        return {"kind": "unknown", "text": str(c)[:200]}
    out: dict[str, Any] = {"kind": str(d.get("kind", "unknown"))}
    if d.get("point_plate_m") is not None:
        out["p"] = _vec(d["point_plate_m"], (6,))
    if d.get("force_n") is not None:
        out["F"] = _vec(d["force_n"], (2,))
    for src, dst in (("face", "face"), ("multi_cause", "why"), ("detail", "detail")):
        if d.get(src):
            out[dst] = str(d[src])[:200]
    if d.get("flush"):
        out["flush"] = [str(x) for x in d["flush"]]
    return out


def geometry_of(receptacle: Any) -> dict[str, Any]:
    """What the replay needs to draw plate and receptacle: boxes (plate frame P, receptacle frame R)."""
    plate = receptacle.plate

    def boxes(bs: Any) -> list[dict[str, Any]]:
        return [{"name": b.name, "size": _vec(b.size_m, (6,)), "xyz": _vec(b.xyz_m, (6,))} for b in bs]

    return {
        "plate": {"boxes": boxes(plate.boxes_in_plate()), "length_m": plate.length_m, "width_m": plate.width_m,
                  "tool_origin_in_plate": _vec(plate.tool_origin_in_plate(), (6,))},
        "receptacle": {"boxes": boxes(receptacle.boxes_in_receptacle()), "opening_m": list(receptacle.opening_m),
                       "clearance_m": receptacle.clearance_m, "rail_m": receptacle.rail_m},
    }


def _open_write(path: str | os.PathLike[str]) -> IO[str]:
    p = Path(path)
    if p.parent and not p.parent.exists():
        raise OSError(f"cannot write the trace {str(p)!r}: the folder {str(p.parent)!r} does not exist")
    if p.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(p, "wb", compresslevel=6), encoding="utf-8", newline="\n")
    return open(p, "w", encoding="utf-8", newline="\n")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=False)


class TraceRecorder:
    """Records every tick of one insertion; pass it in ``observers=`` (it is called ``(root, sensing, tick)``).

    ``path`` is the JSONL file (``.gz``: compressed); ``None`` keeps the lines
    in memory (:meth:`text`, :meth:`save`), for writing only failed runs.
    ``truth`` returns the plate's true pose in the receptacle frame (4x4) or
    None (hardware); :meth:`bind_truth` sets it later (what a simulator
    does once it is built). ``receptacle`` (geometry for drawing) defaults to
    the one the skills were set up with. Call :meth:`finish` with the outcome
    at the end, or use ``with`` and set ``outcome``: a trace without its closing
    line reads as cut off.

    To know which nodes each tick visits, the recorder ticks the root itself
    from the second tick on (``root.tick_once`` on that instance is replaced by
    the same loop over ``root.tick()``, which also collects the visited nodes).
    """

    def __init__(self, path: str | os.PathLike[str] | None = None, *, tree: str | None = None,
                 receptacle: Any = None, truth: Truth | None = None, meta: dict[str, Any] | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.tree_name = tree
        self.receptacle = receptacle
        self.truth = truth
        self.meta = dict(meta or {})
        self._out: IO[str] = io.StringIO() if path is None else _open_write(path)
        self._nodes: list[py_trees.behaviour.Behaviour] = []
        self._index: dict[Any, int] = {}
        self._prev: dict[str, Any] = {}
        self._status: list[str] = []
        self._visited: list[int] | None = None
        self._visited_this: set[Any] = set()
        self._patched = False
        self.ticks = 0
        self.finished = False
        self.bytes_written = 0
        self.outcome: Any = None  # what ``with`` writes in the closing line when it did not get finish()
        self._header_written = False

    # -- wiring ------------------------------------------------------------------------------
    def bind_truth(self, truth: Truth | None) -> None:
        """Use ``truth()`` (plate pose in the receptacle frame, 4x4, or None) for the ``x`` field."""
        self.truth = truth

    def __enter__(self) -> "TraceRecorder":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if not self.finished:
            self.finish(self.outcome, error=None if exc is None else f"{type(exc).__name__}: {exc}")

    @property
    def observers(self) -> tuple["TraceRecorder"]:
        """``(self,)``, for ``observers=recorder.observers``."""
        return (self,)

    # -- recording ---------------------------------------------------------------------------
    def _write(self, obj: Any) -> None:
        line = _dumps(obj) + "\n"
        self._out.write(line)
        self.bytes_written += len(line.encode("utf-8"))

    def _header(self, root: py_trees.behaviour.Behaviour | None, sensing: Any) -> None:
        self._header_written = True
        if root is None:  # finished before the first tick: an empty tree
            self._write({"format": FORMAT, "version": VERSION,
                         "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                         "tree": {"name": self.tree_name, "root": None, "nodes": []}, "params": {},
                         "geometry": geometry_of(self.receptacle) if self.receptacle is not None else None,
                         "truth": self.truth is not None, "visited": "exact", "meta": _plain(self.meta)})
            return
        self._nodes = preorder(root)
        self._index = {n.id: i for i, n in enumerate(self._nodes)}
        params = getattr(sensing, "params", None)
        receptacle = self.receptacle
        if receptacle is None:
            receptacle = next((n.receptacle for n in self._nodes if getattr(n, "receptacle", None) is not None), None)
        infos = describe_tree(root, params)
        header: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "tree": {"name": self.tree_name or root.name, "root": root.name, "nodes": [i.as_json() for i in infos]},
            "params": _plain(asdict(params)) if params is not None and is_dataclass(params) else {},
            "geometry": geometry_of(receptacle) if receptacle is not None else None,
            "truth": self.truth is not None,
            "visited": "exact",
            "meta": _plain(self.meta),
        }
        self._write(header)

    def _tick_once(self, root: py_trees.behaviour.Behaviour) -> None:
        seen = self._visited_this
        for node in root.tick():
            seen.add(node.id)

    def __call__(self, root: py_trees.behaviour.Behaviour, sensing: Any, tick: int) -> None:
        if self.finished:
            raise RuntimeError("TraceRecorder: called after finish()")
        first = not self._nodes
        if first:
            self._header(root, sensing)
        statuses = [STATUS_LETTERS.get(n.status, "I") for n in self._nodes]
        if self._patched:
            visited = sorted(self._index[i] for i in self._visited_this if i in self._index)
        else:  # the first tick ran before the recorder could watch: every node that has a status was ticked
            visited = [i for i, s in enumerate(statuses) if s != "I"]
        self._visited_this = set()
        if not self._patched:
            root.tick_once = functools.partial(self._tick_once, root)  # type: ignore[method-assign]
            self._patched = True
        storage = py_trees.blackboard.Blackboard.storage

        def bb(key: str) -> Any:
            return storage.get(f"{NAMESPACE}/{key}")

        line: dict[str, Any] = {"k": int(tick)}
        sample = bb(KEYS.SAMPLE)
        t = getattr(sample, "t_s", None)
        if t is None:
            t = bb(KEYS.T_S)
        line["t"] = _num(t if t is not None else 0.0, 4)
        changes = {str(i): s for i, s in enumerate(statuses) if first or s != self._status[i]}
        if changes:
            line["s"] = changes
        self._status = statuses
        if visited != self._visited:
            line["v"] = visited
            self._visited = visited
        values: dict[str, Any] = {}
        if sample is not None:
            values["w"] = _vec(sample.wrench_tool, _WRENCH_ND)
            tool = _pose(sample.tool_pose)
            values["tp"], values["tr"] = (None, None) if tool is None else (tool[:3], tool[3:])
            values["fl"] = [str(f) for f in getattr(sample, "faults", ()) or ()] or None
        wa = bb(KEYS.WRENCH)
        if wa is not None:
            values["wa"] = _vec(wa, _WRENCH_ND)
        f = bb(KEYS.FORCE_N)
        if f is not None:
            values["f"] = _num(f, 2)
        values["b"] = _pose(bb(KEYS.BELIEF))
        cmd = _pose(bb(KEYS.COMMAND))
        values["cmd"], values["cmr"] = (None, None) if cmd is None else (cmd[:3], cmd[3:])
        ph = bb(KEYS.PHASE)
        values["ph"] = None if ph is None else str(ph)
        fm = bb(KEYS.FAILURE)
        values["fm"] = None if fm is None else str(fm)
        ok = [bb(KEYS.SENSOR_OK), bb(KEYS.WORKSPACE_OK)]
        values["ok"] = [None if v is None else bool(v) for v in ok]
        values["c"] = _contact(bb(KEYS.CONTACT))
        if self.truth is not None:
            try:
                truth = _pose(self.truth())
            except Exception as exc:  # the truth is for review only: never stop a run for it
                truth = None
                self.meta.setdefault("truth_error", f"{type(exc).__name__}: {exc}")
            values["x"], values["xr"] = (None, None) if truth is None else (truth[:3], truth[3:])
        for k, v in values.items():
            if first or self._prev.get(k, ...) != v:
                if not first or v is not None:
                    line[k] = v
                self._prev[k] = v
        self._write(line)
        self.ticks += 1

    def finish(self, outcome: Any = None, **extra: Any) -> None:
        """Write the closing line (``outcome``: an InsertionOutcome, a dict, or None) and close the file."""
        if self.finished:
            return
        end: dict[str, Any] = {"ticks": self.ticks}
        if outcome is not None:
            d = outcome.as_json() if hasattr(outcome, "as_json") else (asdict(outcome) if is_dataclass(outcome)
                                                                        else outcome)
            end["outcome"] = _plain(d)
        for k, v in extra.items():
            if v is not None:
                end[k] = _plain(v)
        if "truth_error" in self.meta:
            end["truth_error"] = self.meta["truth_error"]
        if not self._header_written:
            self._header(None, None)
        if not self._nodes:
            end["note"] = "no tick was recorded"
        self._write({"end": end})
        self.finished = True
        if self.path is not None:
            self._out.close()

    close = finish

    def text(self) -> str:
        """The recorded lines (in-memory recorders only)."""
        if not isinstance(self._out, io.StringIO):
            raise RuntimeError("TraceRecorder.text(): this recorder writes to a file")
        return self._out.getvalue()

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write an in-memory trace to ``path`` (``.gz``: compressed)."""
        out = _open_write(path)
        with out:
            out.write(self.text())
        return Path(path)


# -- reading -----------------------------------------------------------------------------------
@dataclass
class TraceError(ValueError):
    """Where a trace breaks: the file, the line (1-based), what is wrong, and how much came before."""

    path: str
    line: int
    what: str
    ticks_before: int = 0
    t_before: float | None = None

    def __post_init__(self) -> None:
        super().__init__(self.message)

    @property
    def message(self) -> str:
        if self.ticks_before:
            before = (f"the {self.ticks_before} tick{'s' if self.ticks_before != 1 else ''} before it "
                      f"(up to t = {self.t_before:.2f} s) are readable" if self.t_before is not None else
                      f"the {self.ticks_before} ticks before it are readable")
        else:
            before = "no tick before it is readable"
        return f"{self.path}: line {self.line}: {self.what}; {before}"

    def __str__(self) -> str:
        return self.message


@dataclass
class Trace:
    """A read trace. ``ticks`` hold every field at every tick (carried forward), plus ``status``: one
    letter per node id. ``error`` is where it broke (None when whole); ``end`` the closing record."""

    path: str
    header: dict[str, Any]
    ticks: list[dict[str, Any]] = field(default_factory=list)
    end: dict[str, Any] | None = None
    error: TraceError | None = None

    @property
    def nodes(self) -> list[dict[str, Any]]:
        return list(self.header["tree"]["nodes"])

    @property
    def complete(self) -> bool:
        return self.error is None and self.end is not None

    def times(self) -> list[float]:
        return [float(t["t"]) for t in self.ticks]


def tick_pose(tick: dict[str, Any], position: str, rotation: str | None = None) -> np.ndarray | None:
    """A pose of a read tick as 4x4: ``tick_pose(t, "tp", "tr")`` (tool), ``(t, "x", "xr")`` (true plate),
    ``(t, "cmd", "cmr")`` (last command), ``(t, "b")`` (a 6-vector); None when the tick has none."""
    p = tick.get(position)
    if p is None or any(v is None for v in p):
        return None
    if rotation is None:
        return pose_mat(p)
    r = tick.get(rotation)
    if r is None or any(v is None for v in r):
        return None
    return pose_mat(list(p) + list(r))


def _open_read(path: Path) -> Iterator[bytes]:
    with open(path, "rb") as fh:
        magic = fh.read(2)
    if magic == b"\x1f\x8b":
        with gzip.open(path, "rb") as gz:
            yield from gz
    else:
        with open(path, "rb") as fh:
            yield from fh


def _shown(v: Any, limit: int = 60) -> str:
    """``repr(v)`` cut short for an error message (an integer of more than 4300 digits has none)."""
    try:
        text = repr(v) if not isinstance(v, str) or len(v) <= limit else repr(v[:limit])
    except (ValueError, RecursionError):
        text = f"a {type(v).__name__} too large to print"
    return text if len(text) <= limit else text[:limit] + "..."


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _finite(x: Any) -> bool:
    """A number (not a bool) that is finite, even an integer too large for a float."""
    try:
        return _is_num(x) and math.isfinite(x)
    except OverflowError:
        return False


def _check_vec(v: Any, n: int, nullable: bool, rotation: slice | None = None) -> bool:
    if v is None:
        return nullable
    if not (isinstance(v, list) and len(v) == n and all(x is None or _finite(x) for x in v)):
        return False
    # a rotation vector must have a finite angle (its norm, squared on the way), or the pose it gives is undefined
    return rotation is None or None in v[rotation] or math.isfinite(sum(float(x) * float(x) for x in v[rotation]))


#: where the rotation vector sits in the vectors that hold one (a pose, or a rotation alone)
_ROTATION = {"b": slice(3, 6), "tr": slice(0, 3), "cmr": slice(0, 3), "xr": slice(0, 3)}


def _duration_ok(d: Any) -> bool:
    """A timeout's duration: a finite number >= 0, in milliseconds too (the BT.CPP export writes ``msec``)."""
    return _finite(d) and d >= 0 and math.isfinite(float(d) * 1000.0)


def _check_node(n: Any, i: int, count: int) -> str | None:
    """What is wrong with node ``i`` of a header's tree (None: nothing). Ids are in preorder: a node's parent
    comes before it and its children after it."""
    if not isinstance(n, dict) or n.get("id") != i or not isinstance(n.get("name"), str):
        return f"the header's tree node {i} is malformed"
    for key in ("cls", "kind", "doc"):
        if not isinstance(n.get(key, ""), str):
            return f"the header's tree node {i}: {key} is not text"
    parent = n.get("parent")
    if parent is not None and not (isinstance(parent, int) and not isinstance(parent, bool) and 0 <= parent < i):
        return f"the header's tree node {i}: parent is not the id of a node before it"
    children = n.get("children", [])
    if not isinstance(children, list) or not all(isinstance(c, int) and not isinstance(c, bool) and i < c < count
                                                 for c in children):
        return f"the header's tree node {i}: children are not ids of nodes after it"
    if n.get("memory") is not None and not isinstance(n["memory"], bool):
        return f"the header's tree node {i}: memory is not true, false or null"
    params = n.get("params", {})
    if not isinstance(params, dict):
        return f"the header's tree node {i}: params are not an object"
    if n.get("kind") == "timeout" and "duration_s" in params and not _duration_ok(params["duration_s"]):
        return f"the header's tree node {i}: the timeout's duration_s is not a finite number of seconds >= 0"
    for key in ("reads", "writes"):
        keys = n.get(key, [])
        if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
            return f"the header's tree node {i}: {key} are not a list of blackboard keys"
    return None


#: the largest size or position [m] a header's drawing geometry may give (the replay adds, halves and divides them)
_GEOMETRY_MAX_M = 1e6


def _check_geometry(g: Any) -> str | None:
    """What is wrong with a header's drawing geometry (None: nothing, or no geometry), as the replay reads it:
    the boxes of the plate and the receptacle (a name, a size and a position each) and the plate's tool origin."""
    def triple(v: Any) -> bool:
        return isinstance(v, list) and len(v) == 3 and all(_finite(x) and abs(x) <= _GEOMETRY_MAX_M for x in v)

    if g is None:
        return None
    if not isinstance(g, dict):
        return "the header's geometry is not an object"
    for part in ("plate", "receptacle"):
        d = g.get(part)
        if not isinstance(d, dict) or not isinstance(d.get("boxes"), list):
            return f"the header's geometry has no {part} boxes"
        for j, b in enumerate(d["boxes"]):
            if not (isinstance(b, dict) and isinstance(b.get("name"), str) and triple(b.get("size"))
                    and triple(b.get("xyz"))):
                return (f"the header's geometry: {part} box {j} is not a name, a size and a position (3 finite "
                        f"numbers of at most {_GEOMETRY_MAX_M:g} m each)")
    if not triple(g["plate"].get("tool_origin_in_plate")):
        return (f"the header's geometry: the plate's tool_origin_in_plate is not 3 finite numbers of at most "
                f"{_GEOMETRY_MAX_M:g} m")
    return None


def _check_header(h: Any) -> str | None:
    if not isinstance(h, dict):
        return "the first line is not a trace header (a JSON object)"
    if h.get("format") != FORMAT:
        return f"not an autoinsert trace (the header's format is {_shown(h.get('format'))}, expected {FORMAT!r})"
    v = h.get("version")
    if not isinstance(v, int) or v < 1:
        return f"the header has no valid format version ({_shown(v)})"
    if v > VERSION:
        return f"written by a newer autoinsert (trace format version {v}; this one reads up to {VERSION})"
    tree = h.get("tree")
    if not isinstance(tree, dict) or not isinstance(tree.get("nodes"), list):
        return "the header has no tree nodes"
    for i, n in enumerate(tree["nodes"]):
        problem = _check_node(n, i, len(tree["nodes"]))
        if problem:
            return problem
    return _check_geometry(h.get("geometry"))


def _check_tick(d: dict[str, Any], n_nodes: int, prev: dict[str, Any] | None) -> str | None:
    k = d.get("k")
    if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < 2 ** 63:
        return f"no tick index (k = {_shown(k)})"
    if prev is not None and k != prev["k"] + 1:
        return f"tick {k} follows tick {prev['k']} (ticks missing or out of order)"
    t = d.get("t")
    if not _finite(t):
        return f"tick {k}: no time (t = {_shown(t)})"
    if prev is not None and t < prev["t"]:
        return f"tick {k}: time goes back ({t} s after {prev['t']} s)"
    s = d.get("s", {})
    if not isinstance(s, dict):
        return f"tick {k}: statuses (s) are not an object"
    for key, val in s.items():
        # (a key of thousands of digits is no node either: int() refuses more than 4300)
        if not (key.isascii() and key.isdigit()) or len(key) > 18 or int(key) >= n_nodes:
            return f"tick {k}: status for unknown node {_shown(key)} (the tree has {n_nodes} nodes)"
        if not isinstance(val, str) or val not in _LETTERS:
            return f"tick {k}: node {key} has unknown status {_shown(val)} (expected one of R, S, F, I)"
    if prev is None and len(s) != n_nodes:
        return f"tick {k}: the first tick must give every node's status ({len(s)} of {n_nodes})"
    v = d.get("v")
    if v is not None and not (isinstance(v, list) and all(isinstance(i, int) and 0 <= i < n_nodes for i in v)):
        return f"tick {k}: visited nodes (v) are not node ids"
    for keys, n in ((_VEC6_KEYS, 6), (_VEC3_KEYS, 3)):
        for key in keys:
            if key in d and not _check_vec(d[key], n, key in _NULLABLE, _ROTATION.get(key)):
                return f"tick {k}: {key} is not a list of {n} finite numbers"
    if isinstance(d.get("wa"), list) and any(x is not None and abs(x) > _WRENCH_MAX for x in d["wa"]):
        return f"tick {k}: wa is not a wrench of at most {_WRENCH_MAX:g} N or Nm per component"
    if "f" in d and not (d["f"] is None or _finite(d["f"])):
        return f"tick {k}: f is not a number"
    if "c" in d and not (d["c"] is None or isinstance(d["c"], dict)):
        return f"tick {k}: the contact estimate (c) is not an object"
    return None


def read_trace(path: str | os.PathLike[str], *, strict: bool = False) -> Trace:
    """Read a trace; a broken or cut-off one returns what came before, with ``error`` saying where.

    ``strict`` raises the :class:`TraceError` instead. A file whose header
    cannot be read raises it always (nothing to show).
    """
    p = Path(path)
    name = str(path)
    if not p.is_file():
        raise FileNotFoundError(f"no trace file {name!r}")
    lines = _open_read(p)
    trace: Trace | None = None
    prev: dict[str, Any] | None = None
    state: dict[str, Any] = {}
    status: list[str] = []
    lineno = 0
    last_raw = b""
    try:
        for raw in lines:
            lineno += 1
            last_raw = raw
            err = _read_line(raw, lineno, name, trace)
            if isinstance(err, TraceError):
                return _broken(trace, err, strict)
            obj = err
            if trace is None:
                problem = _check_header(obj)
                if problem:
                    raise TraceError(name, lineno, problem)
                trace = Trace(path=name, header=obj)
                continue
            if trace.end is not None:
                return _broken(trace, _err(trace, lineno, "more lines after the closing line"), strict)
            if isinstance(obj, dict) and "end" in obj and "k" not in obj:
                if not isinstance(obj["end"], dict):
                    return _broken(trace, _err(trace, lineno, "the closing line's end is not an object"), strict)
                trace.end = obj["end"]
                continue
            if not isinstance(obj, dict):
                return _broken(trace, _err(trace, lineno, "not a tick (a JSON object)"), strict)
            problem = _check_tick(obj, len(trace.header["tree"]["nodes"]), prev)
            if problem:
                return _broken(trace, _err(trace, lineno, problem), strict)
            if prev is None:
                status = ["I"] * len(trace.header["tree"]["nodes"])
            for key, val in obj.get("s", {}).items():
                status[int(key)] = val
            for key in _CARRIED:
                if key in obj:
                    state[key] = obj[key]
            tick = dict(state)
            tick["k"] = obj["k"]
            tick["t"] = obj["t"]
            tick["s"] = obj.get("s", {})
            tick["status"] = "".join(status)
            tick["line"] = lineno
            trace.ticks.append(tick)
            prev = obj
    except (EOFError, gzip.BadGzipFile, OSError, zlib.error) as exc:
        if trace is None:
            raise TraceError(name, lineno + 1, f"the file cannot be read ({exc})") from None
        return _broken(trace, _err(trace, lineno + 1, f"the compressed file is cut short or damaged ({exc})"),
                       strict)
    finally:
        lines.close()  # type: ignore[attr-defined]
    if trace is None:
        raise TraceError(name, 1, "the file is empty (no header line)")
    if trace.end is None:
        cut = "" if last_raw.endswith(b"\n") else " (its last line has no line end)"
        what = (f"the trace stops after line {lineno} without its closing line{cut}: the run was cut off or the "
                "file truncated")
        return _broken(trace, _err(trace, lineno + 1, what), strict)
    return trace


def _read_line(raw: bytes, lineno: int, name: str, trace: Trace | None) -> Any:
    cut = not raw.endswith(b"\n")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return _err(trace, lineno, f"not UTF-8 text ({exc.reason} at byte {exc.start})", name)
    if not text.strip():
        return _err(trace, lineno, "an empty line", name)
    try:
        return json.loads(text)
    except RecursionError:
        return _err(trace, lineno, "not valid JSON (nested too deeply to read)", name)
    except ValueError as exc:
        if cut:
            return _err(trace, lineno, "the line is cut short: the file ends in the middle of it (truncated?)", name)
        return _err(trace, lineno, f"not valid JSON ({exc})", name)


def _err(trace: Trace | None, lineno: int, what: str, name: str = "") -> TraceError:
    if trace is None:
        return TraceError(name, lineno, what)
    last = trace.ticks[-1]["t"] if trace.ticks else None
    return TraceError(trace.path, lineno, what, len(trace.ticks), last)


def _broken(trace: Trace | None, err: TraceError, strict: bool) -> Trace:
    if trace is None or strict:
        raise err
    trace.error = err
    return trace
