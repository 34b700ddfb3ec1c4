"""The skeleton file format (JSON or TOML) and its validation.

:func:`skeleton_from_dict` checks a description rule by rule (every error names the link and
the rule broken) and builds the :class:`~warpose.skel.model.Skeleton`;
:func:`read_skeleton_file` reads a file, with a size limit so a huge file is refused fast.

File format (JSON or TOML), everything expressed in the root frame at the rest pose
(Z up; angles in degrees; quaternions (x, y, z, w))::

    {
      "name": "arm",
      "root": "base",                       # name of the free root frame (default "root")
      "epsilon": 0.1,                       # optional: collision weight of Eq. 1
      "exclude_pairs": [["a", "b"]],        # optional: link pairs never tested for collision
      "links": [
        {"name": "upper", "parent": "base",
         "length": [0.25, 0.35],            # [m], lower and upper bound
         "radius": [0.2, 0.4],              # fraction of half the length, in [0, 1]
         "direction": [0, 0, 1],            # rest direction in the root frame (default:
                                            #   the parent's, +Z under the root)
         "attach": 1.0,                     # where on the parent it starts: 0 = its start,
                                            #   1 = its end (default); ignored under the root
         "rotation": [                      # degrees of freedom, applied in this order
           {"axis": [1, 0, 0], "range": [-90, 90]},
           {"lower": [0, 0, 0, 1], "upper": [0, 0, 0.7071068, 0.7071068]}
         ]}
      ]
    }

Rotation axes are given in the root frame at the rest pose; the joint of a link turns it
(and its subtree) about its start point. Links are stored in depth-first order, parents
first, children in file order: every subtree is a contiguous range of links, and of
genome slots.

Genome layout of one individual (see :class:`~warpose.skel.table.DofTable`): slots 0-2 the root position [m],
3-6 the root quaternion (x, y, z, w), then the free link parameters in [0, 1], link by
link (length, radius, rotations).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import SkeletonError
from ..quat import quat_from_axis_angle
from ..strict_json import MAX_JSON_DEPTH, json_depth
from .model import JointDof, Link, Skeleton, build_skeleton

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["MAX_LINKS", "MAX_FILE_BYTES", "skeleton_from_dict", "read_skeleton_file"]

MAX_LINKS = 1000  # most links a skeleton may have (collision pairs grow as L^2 / 2: 1000 links, ~500,000 pairs)
# largest skeleton file read [bytes], so a file is refused fast rather than parsed for seconds
# (a 1000-link skeleton with three rotations per link is 0.85 MB of indented JSON, 0.25 MB of TOML)
MAX_FILE_BYTES = {".json": 4 * 2**20, ".toml": 1 * 2**20}
_QUAT_TOL = 1e-3


def _float(x) -> float:
    """float(x), with integers too large for a float (JSON allows any size) as infinity."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _unit(v: np.ndarray) -> np.ndarray | None:
    """v normalised, None for the zero vector; scaled first so huge components do not overflow."""
    m = float(np.max(np.abs(v)))
    if m == 0.0:
        return None
    u = v / m
    return u / np.linalg.norm(u)


def _err(link: str | None, msg: str) -> SkeletonError:
    return SkeletonError(f"link {link!r}: {msg}" if link is not None else msg)


def _num_pair(d: dict, key: str, link: str) -> tuple[float, float]:
    v = d.get(key)
    if v is None:
        raise _err(link, f"missing '{key}' (a [lower, upper] pair)")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v]
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise _err(link, f"'{key}' must be a number or a [lower, upper] pair of numbers, got {v!r}")
    lo, hi = _float(v[0]), _float(v[1])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _err(link, f"'{key}' bounds must be finite, got {v!r}")
    if lo > hi:
        raise _err(link, f"'{key}' lower bound {lo} is above upper bound {hi}")
    return lo, hi


def _vec(v, n: int, what: str, link: str) -> np.ndarray:
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise _err(link, f"{what} must be a list of {n} numbers, got {v!r}")
    a = np.array([_float(x) for x in v], dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise _err(link, f"{what} must be finite, got {v!r}")
    return a


def _quat(v, what: str, link: str) -> tuple[float, float, float, float]:
    q = _vec(v, 4, what, link)
    if _unit(q) is None:
        raise _err(link, f"{what} is a zero quaternion")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > _QUAT_TOL:
        raise _err(link, f"{what} is not a unit quaternion (norm {n:.6g}); quaternions are (x, y, z, w)")
    return tuple(float(x) for x in q / n)


def _parse_dof(d, link: str, i: int) -> JointDof:
    what = f"rotation {i}"
    if not isinstance(d, dict):
        raise _err(link, f"{what} must be an object with 'axis' and 'range' or 'lower' and 'upper'")
    if "axis" in d:
        axis = _unit(_vec(d["axis"], 3, f"{what} axis", link))
        if axis is None:
            raise _err(link, f"{what} axis is the zero vector")
        rng = d.get("range")
        if not (isinstance(rng, (list, tuple)) and len(rng) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in rng)):
            raise _err(link, f"{what} needs 'range': [lower, upper] in degrees, got {rng!r}")
        lo, hi = _float(rng[0]), _float(rng[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise _err(link, f"{what} range must be finite, got {rng!r}")
        if lo > hi:
            raise _err(link, f"{what} lower bound {lo} is above upper bound {hi}")
        if hi - lo >= 360.0:
            raise _err(link, f"{what} range spans {hi - lo} degrees; it must span less than 360")
        qlo = quat_from_axis_angle(axis, math.radians(lo))
        qhi = quat_from_axis_angle(axis, math.radians(hi))
        if float(np.dot(qlo, qhi)) > 1.0 - 1e-12:
            qhi = qlo  # a negligible range is fixed, as for quaternion bounds (so to_dict round-trips)
        return JointDof(tuple(float(x) for x in qlo), tuple(float(x) for x in qhi))
    if "lower" in d or "upper" in d:
        if "lower" not in d or "upper" not in d:
            raise _err(link, f"{what} needs both 'lower' and 'upper' quaternions")
        lo = _quat(d["lower"], f"{what} lower quaternion", link)
        hi = _quat(d["upper"], f"{what} upper quaternion", link)
        if float(np.dot(lo, hi)) > 1.0 - 1e-12 and not np.allclose(lo, hi):
            hi = lo
        return JointDof(lo, hi)
    raise _err(link, f"{what} must have 'axis' and 'range', or 'lower' and 'upper'")


def skeleton_from_dict(data: dict, *, source: str = "skeleton") -> Skeleton:
    """Validate a skeleton description (the file format) and build a :class:`Skeleton`.

    Raises:
        SkeletonError: naming the link and the rule broken.
    """
    if not isinstance(data, dict):
        raise SkeletonError(f"{source}: a skeleton must be an object with 'links'")
    name = data.get("name", source)
    root = data.get("root", "root")
    if isinstance(root, dict):
        root = root.get("name", "root")
    if not isinstance(root, str) or not root:
        raise SkeletonError(f"{source}: 'root' must be a non-empty name")
    eps = data.get("epsilon", 0.1)
    if not isinstance(eps, (int, float)) or isinstance(eps, bool) or not math.isfinite(_float(eps)) or eps < 0:
        raise SkeletonError(f"{source}: 'epsilon' must be a number >= 0, got {eps!r}")
    raw = data.get("links")
    if not isinstance(raw, list) or not raw:
        raise SkeletonError(f"{source}: 'links' must be a non-empty list")
    if len(raw) > MAX_LINKS:
        raise SkeletonError(f"{source}: {len(raw)} links, more than the {MAX_LINKS} warpose takes "
                            f"(self-collision pairs grow as the square of the links)")

    names: list[str] = []
    seen_names: set[str] = set()
    for i, d in enumerate(raw):
        if not isinstance(d, dict):
            raise SkeletonError(f"{source}: link {i} must be an object")
        n = d.get("name")
        if not isinstance(n, str) or not n:
            raise SkeletonError(f"{source}: link {i} needs a non-empty 'name'")
        if n == root:
            raise _err(n, f"has the root's name {root!r}")
        if n in seen_names:
            raise _err(n, "name is used twice")
        names.append(n)
        seen_names.add(n)

    parents: dict[str, str] = {}
    for d in raw:
        n = d["name"]
        p = d.get("parent")
        if p is None:
            raise _err(
                n,
                f"has no parent: a skeleton has exactly one root ({root!r}); more than one root is not "
                f"allowed, give 'parent': {root!r} to attach the link to it",
            )
        if not isinstance(p, str):
            raise _err(n, f"'parent' must be a link name, got {p!r}")
        if p != root and p not in seen_names:
            raise _err(n, f"unknown parent {p!r}")
        if p == n:
            raise _err(n, "is its own parent (cycle)")
        parents[n] = p
    # cycles: follow parents up to the root or a link already known to reach it; every link
    # is walked over once, so this takes time linear in the number of links
    state: dict[str, int] = {}  # 1: on the current walk, 2: reaches the root
    for n in names:
        path = []
        p = n
        while p != root and state.get(p) != 2:
            if state.get(p) == 1:
                cyc = path[path.index(p):]
                position = {m: i for i, m in enumerate(names)}
                first = min(cyc, key=position.__getitem__)
                k = cyc.index(first)
                loop = cyc[k:] + cyc[:k] + [first]
                if len(loop) > 12:
                    loop = loop[:6] + ["..."] + loop[-5:]
                raise _err(first, f"is part of a cycle ({' -> '.join(loop)})")
            state[p] = 1
            path.append(p)
            p = parents[p]
        for q in path:
            state[q] = 2

    by_name = {d["name"]: d for d in raw}
    children: dict[str, list[str]] = {root: []}
    for n in names:
        children.setdefault(n, [])
    for n in names:
        children[parents[n]].append(n)
    # depth-first order (parents first, children in file order), without recursion
    order: list[str] = []
    stack = list(reversed(children[root]))
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(reversed(children[n]))

    links: list[Link] = []
    rest_dir: dict[str, np.ndarray] = {root: np.array([0.0, 0.0, 1.0])}
    for n in order:
        d = by_name[n]
        length = _num_pair(d, "length", n)
        if length[0] < 0:
            raise _err(n, f"negative length {length[0]}")
        radius = _num_pair(d, "radius", n)
        if radius[0] < 0.0 or radius[1] > 1.0:
            raise _err(n, f"radius fraction {list(radius)} outside [0, 1] (radius is a fraction of half the length)")
        if "direction" in d:
            direction = _unit(_vec(d["direction"], 3, "direction", n))
            if direction is None:
                raise _err(n, "direction is the zero vector")
        else:
            direction = rest_dir[parents[n]]
        rest_dir[n] = direction
        attach = d.get("attach", 1.0)
        if not isinstance(attach, (int, float)) or isinstance(attach, bool) or not (0.0 <= attach <= 1.0):
            raise _err(n, f"'attach' must be a number in [0, 1], got {attach!r}")
        rot = d.get("rotation", [])
        if not isinstance(rot, list):
            raise _err(n, "'rotation' must be a list of degrees of freedom")
        if len(rot) > 3:
            raise _err(n, f"has {len(rot)} rotational degrees of freedom; at most 3 (cascade links for more)")
        dofs = tuple(_parse_dof(r, n, i) for i, r in enumerate(rot))
        links.append(Link(n, parents[n], length, radius, tuple(float(x) for x in direction), float(attach), dofs))
    if not any(l.length[1] > 0.0 for l in links):
        raise SkeletonError(f"{source}: every link has zero length, so the skeleton has no capsule to fit; "
                            "give at least one link a length above 0")
    exclude = data.get("exclude_pairs", [])
    if not isinstance(exclude, list) or not all(isinstance(x, list) and len(x) == 2 for x in exclude):
        raise SkeletonError(f"{source}: 'exclude_pairs' must be a list of [link, link] pairs")
    for a, b in exclude:
        for x in (a, b):
            if x not in by_name:
                raise SkeletonError(f"{source}: 'exclude_pairs' names unknown link {x!r}")
    radius_slots = solid = None
    for key in ("radius_slot", "solid"):
        for d in raw:
            if key in d and not isinstance(d[key], bool):
                raise _err(d["name"], f"'{key}' must be true or false, got {d[key]!r}")
    if any("radius_slot" in d for d in raw):  # a kept slot of a fixed radius (the CEL linear model)
        radius_slots = [bool(by_name[l.name].get("radius_slot", l.radius[1] > l.radius[0])) for l in links]
    if any("solid" in d for d in raw):  # collision membership other than the bounds give
        solid = [bool(by_name[l.name].get("solid", l.length[1] > 0.0 and l.radius[1] > 0.0)) for l in links]
    return build_skeleton(str(name), root, tuple(links), float(eps), radius_slots=radius_slots, solid=solid,
                          exclude=tuple((str(a), str(b)) for a, b in exclude))


def read_skeleton_file(path: Path) -> dict:
    """The description in a JSON or TOML skeleton file (by extension; anything else is read as
    JSON), refused before parsing when larger than :data:`MAX_FILE_BYTES`.

    Raises:
        SkeletonError: the file is unreadable, too large, not UTF-8, or not valid JSON/TOML.
    """
    suffix = path.suffix.lower()
    limit = MAX_FILE_BYTES.get(suffix, MAX_FILE_BYTES[".json"])
    try:
        size = path.stat().st_size
        if size > limit:
            raise SkeletonError(f"{path}: skeleton file is {size / 2**20:.1f} MiB, larger than the {limit / 2**20:g} MiB "
                                f"warpose reads ({MAX_LINKS} links fit in far less)")
        text = path.read_bytes()
    except OSError as e:
        raise SkeletonError(f"{path}: cannot read skeleton file ({e.strerror or e})") from None
    try:
        s = text.decode("utf-8")
    except UnicodeDecodeError:
        raise SkeletonError(f"{path}: skeleton file is not UTF-8 text (expected JSON or TOML)") from None
    kind, parse = ("TOML", tomllib.loads) if suffix == ".toml" else ("JSON", json.loads)
    if kind == "JSON" and json_depth(text, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:  # before the parser's recursion
        raise SkeletonError(f"{path}: not valid JSON (nested more than {MAX_JSON_DEPTH} levels deep)")
    try:
        return parse(s)
    except RecursionError:
        reason = "nested too deeply"
    except ValueError as e:  # a syntax error (JSONDecodeError, TOMLDecodeError), or an integer beyond Python's digit limit
        reason = f"{e.msg} at line {e.lineno} column {e.colno}" if isinstance(e, json.JSONDecodeError) else str(e)
    raise SkeletonError(f"{path}: not valid {kind} ({reason})")
