"""``warpose view``: an interactive 3D view of results in the browser (viser, a three.js scene).

``warpose view RESULT.json | FOLDER | track.jsonl`` serves a page (``http://127.0.0.1:8080`` by
default) showing, for each frame:

* the cloud the pose was inferred from (``/cloud``): the result's ``source`` file, read as
  ``warpose infer`` read it (a depth PNG with the intrinsics and depth scale the result JSON
  records, cleaned with the clean-up settings it records), or the files given with ``--cloud``;
  at most ``max_points`` of them (a fixed random subset);
* the fitted capsules (``/fit/capsules/<k>_<link>``), coloured by side as in the result picture
  (:func:`warpose.plot.link_colors`: left blue, right red, centre green), and the joint names as
  labels (``/fit/joints/<joint>``);
* the runner-up hypotheses, where the result holds them (a ``hypotheses`` list of poses, each
  with the result's ``link_origin``, ``link_rotation``, ``link_length``, ``link_radius`` and
  optionally ``fitness``, or a ``genome`` of the result's skeleton), as translucent capsules
  (``/hypotheses/<j>/<k>_<link>``) that a check box shows or hides;
* for a sequence (a folder of ``*_result.json``, in name order, or a ``.jsonl`` file of one
  result per line) a frame slider and a play button.

Every result is read and checked before the server starts (a bad one is one
:class:`~warpose.errors.InputError`; a NaN or infinite number in a result's link arrays is one,
naming the file and the field; a runner-up hypothesis holding one is left out with a warning; a
``.jsonl`` track whose last line was cut off by a kill is shown without that line, with a
warning); a frame's cloud is read when the frame is first shown. World frame: Z up, meters. The
view opens framed (:func:`frame_camera`): looking at the middle of the first frame's cloud and
skeleton from the depth camera's side, a little above, near enough that the two fill the view;
"Reset View" returns there. Joint names are anchored by side (:data:`LABEL_ANCHORS`): a left
joint's name sits above and left of it, a right joint's below and right, a centre joint's above
and right, so the names of two joints seen one behind the other never cover each other. The
panel says where the controls are (:data:`CONTROLS_HELP`).

The page answers only requests addressed to it: the HTTP ``Host`` header (and a WebSocket's or a
request's ``Origin``, where the browser sends one) must name the served port on ``127.0.0.1``,
``localhost``, ``[::1]``, the address the connection came in on or the ``host`` asked for;
anything else (another web site's page, a DNS-rebinding name) gets HTTP 403 before any scene
data. Every string that comes from a file (skeleton, variant, paths, notes) is escaped before it
reaches the page's markdown (viser renders raw HTML there).
"""

from __future__ import annotations

import contextlib
import errno
import http
import io
import ipaddress
import json
import math
import socket
import threading
import time
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import urlsplit

import numpy as np

from .camera import Intrinsics, load_intrinsics
from .clean import CleanConfig, clean_cloud
from .errors import InputError, OptionError, WarposeError, WarposeWarning
from .io import depth_to_points, load_cloud, read_depth_png, read_json, read_json_lines
from .plot import facing, link_colors, link_sides
from .plot import posed_of as posed
from .skeleton import load_skeleton, skeleton_from_dict

__all__ = ["Frame", "load_frames", "frame_cloud", "capsule_mesh", "frame_camera", "Viewer", "serve", "MAX_POINTS",
           "DEFAULT_PORT", "LABEL_ANCHORS", "CONTROLS_HELP"]

#: Default cap on the cloud points sent to the browser per frame.
MAX_POINTS = 100_000
_CLOUD_RGB = (110, 135, 190)
_HYPOTHESIS_RGB = (200, 200, 200)
#: The first port tried when none is given (then the next ones, up to ``DEFAULT_PORT + 99``).
DEFAULT_PORT = 8080
_PORT_TRIES = 100
_RESOLVE_SECONDS = 5.0
#: Where a joint's name sits against its joint on the screen, by the joint's side
#: (:func:`warpose.plot.link_sides`): each side its own quadrant, so two names at one point never overlap.
LABEL_ANCHORS = {"left": "bottom-right", "right": "top-left", "centre": "bottom-left"}
#: The panel's note on the controls (viser's mouse and keyboard camera controls).
CONTROLS_HELP = ("**Controls**: drag to turn the view, right-drag to pan, scroll to zoom; keys W A S D move, Q E "
                 "down and up, the arrows turn. **Reset View** (under the sliders icon at the top of this panel) "
                 "returns to the first view.")
#: The middle share of the view (in height and width) that the framed scene fills.
_FILL = 0.75
_ELEVATION = math.radians(15.0)  # the framed view looks a little down on the scene
#: The link arrays of a result (and of a hypothesis given by them), which must be finite.
_LINK_ARRAYS = ("link_origin", "link_rotation", "link_length", "link_radius", "joint_positions")


@dataclass
class Frame:
    """One result to show.

    Attributes:
        result: the result JSON as read (``"format": "warpose-result/1"``).
        origin: where it came from (a file, or ``file:line`` of a ``.jsonl``).
        base: the folder relative paths in the result (``source``) are also tried against.
        cloud: (N, 3) world points [m] once loaded (see :func:`frame_cloud`), else None.
        cloud_note: why there is no cloud, when there is none.
    """

    result: dict
    origin: str
    base: Path
    cloud: np.ndarray | None = None
    cloud_note: str = ""
    hypotheses: list = field(default_factory=list)


def _check_result(d, where: str) -> dict:
    if not isinstance(d, dict) or d.get("format") != "warpose-result/1":
        raise InputError(f"{where}: not a warpose result (expected \"format\": \"warpose-result/1\")")
    for key in ("link_names", "link_origin", "link_rotation", "link_length", "link_radius", "joint_names",
                "joint_positions"):
        if key not in d:
            raise InputError(f"{where}: result is missing {key!r}")
    hyp = d.get("hypotheses", [])
    if hyp is None:
        hyp = []
    if not isinstance(hyp, list):
        raise InputError(f"{where}: 'hypotheses' must be a list of poses, got {type(hyp).__name__}")
    for key in _LINK_ARRAYS:
        bad = _not_finite(d[key])
        if bad:
            raise InputError(f"{where}: result field {key!r} {bad}")
    return d


def _not_finite(v) -> str:
    """Why ``v`` is no array of finite numbers ("" when it is one); the shapes are checked later."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return ""  # not numbers at all: the shape check says so
    if a.size and not np.isfinite(a).all():
        n = int(np.size(a) - np.isfinite(a).sum())
        return f"holds {n} NaN or infinite number{'s' if n != 1 else ''}"
    return ""


def _read_json(p: Path) -> dict:
    return read_json(p, "result")


def _warn(msg: str) -> None:
    warnings.warn(msg, WarposeWarning, stacklevel=3)


def _read_jsonl(p: Path, warn) -> list[tuple[int, object]]:
    """The lines of a ``.jsonl`` of results, as ``warpose track`` reads its own on resume: a last
    line without its newline that is no JSON (cut off when a tracker was killed) is left out with
    a warning; a bad line anywhere else is an error."""
    lines = read_json_lines(p, "results", complete_only=True)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read ({e})") from None
    pieces = text.split("\n")
    last = pieces[-1]
    if last.strip():  # a last line without its newline: complete (hand-written) or cut off
        n = len(pieces)
        try:
            lines.append((n, json.loads(last)))
        except (ValueError, RecursionError):
            warn(f"{p}:{n}: the last line is cut off (no newline at its end and no JSON, as a track killed while "
                 f"writing it leaves it); showing the {len(lines)} line{'s' if len(lines) != 1 else ''} before it")
    return lines


def load_frames(target, *, warn=None) -> list[Frame]:
    """The frames of a result file, a folder of ``*_result.json`` (name order) or a ``.jsonl``
    file (one result per line; blank lines skipped). Clouds are not loaded yet.

    Args:
        target: the file or folder.
        warn: callable(str) for what is left out (a ``.jsonl``'s cut-off last line, a runner-up
            hypothesis holding NaN); default :func:`warnings.warn` of a
            :class:`~warpose.errors.WarposeWarning` (the command line prints it as one line).

    Raises:
        InputError: a missing path, an empty folder or file, a line or file that is no result,
            a NaN or infinite number in a result's link arrays (the message names the file and
            the field).
    """
    warn = warn or _warn
    p = Path(target)
    if not p.exists():
        raise InputError(f"{p}: no such result file or folder")
    frames = []
    if p.is_dir():
        files = sorted(q for q in p.glob("*_result.json") if q.is_file())
        if not files:
            raise InputError(f"{p}: folder holds no *_result.json")
        for f in files:
            frames.append(Frame(_check_result(_read_json(f), str(f)), str(f), f.parent))
    elif p.suffix.lower() == ".jsonl":
        for n, d in _read_jsonl(p, warn):
            frames.append(Frame(_check_result(d, f"{p}:{n}"), f"{p}:{n}", p.parent))
        if not frames:
            raise InputError(f"{p}: holds no result (one result JSON per line)")
    else:
        frames.append(Frame(_check_result(_read_json(p), str(p)), str(p), p.parent))
    for fr in frames:
        hyps = [_hypothesis(h, fr, j, warn) for j, h in enumerate(fr.result.get("hypotheses") or [])]
        fr.hypotheses = [h for h in hyps if h is not None]
    return frames


def _posed(obj):
    return posed(obj)


def _posed_frame(fr: Frame):
    """The frame's result posed, a malformed one refused naming its file."""
    try:
        return _posed(_result_obj(fr.result))
    except InputError as e:
        raise InputError(f"{fr.origin}: {e}") from None
    except (TypeError, ValueError) as e:  # e.g. "fitness": "x" in the picture's info line
        raise InputError(f"{fr.origin}: malformed result ({e})") from None


def _result_obj(d: dict) -> SimpleNamespace:
    """The result dict as the attribute object :func:`warpose.plot.posed_of` reads."""
    def number(k, default):
        v = d.get(k)
        return v if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else default

    return SimpleNamespace(**{k: d.get(k) for k in ("skeleton", "variant", "link_names", "link_origin",
                                                     "link_rotation", "link_length", "link_radius", "joint_positions",
                                                     "skeleton_def")},
                           fitness=number("fitness", float("nan")), evals=number("evals", 0),
                           skeleton_object=lambda: _skeleton_of(d))


def _skeleton_of(d: dict):
    if d.get("skeleton_def"):
        return skeleton_from_dict(d["skeleton_def"], source=str(d.get("skeleton")))
    return load_skeleton(d.get("skeleton"))


def _hypothesis(h, fr: Frame, j: int, warn=_warn):
    """A runner-up pose as ``(posed, fitness)``: link arrays like a result's, or a genome; None
    (and a warning) for one holding a NaN or infinite number."""
    where = f"{fr.origin}: hypotheses[{j}]"
    if not isinstance(h, dict):
        raise InputError(f"{where}: expected a pose object, got {type(h).__name__}")
    for key in _LINK_ARRAYS if "link_origin" in h else ("genome",):
        bad = _not_finite(h[key]) if key in h else ""
        if bad:
            warn(f"{where}: {key!r} {bad}; this runner-up hypothesis is not shown")
            return None
    try:
        if "link_origin" in h:
            obj = SimpleNamespace(link_names=fr.result["link_names"], **{k: h.get(k) for k in (
                "link_origin", "link_rotation", "link_length", "link_radius", "joint_positions")})
            if obj.joint_positions is None:
                obj.joint_positions = np.zeros((0, 3))
            posed = _posed(obj)
        elif "genome" in h:
            posed = _posed((_skeleton_of(fr.result), np.asarray(h["genome"], dtype=np.float64)))
        else:
            raise InputError(f"{where}: a hypothesis needs link_origin, link_rotation, link_length, link_radius or a genome")
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    if len(posed.origin) != len(fr.result["link_names"]):
        raise InputError(f"{where}: {len(posed.origin)} links, the result has {len(fr.result['link_names'])}")
    fit = h.get("fitness")
    return posed, (float(fit) if isinstance(fit, (int, float)) and math.isfinite(fit) else None)


# ----------------------------------------------------------------------- clouds


def _source_path(src: str, base: Path) -> Path | None:
    p = Path(src)
    for cand in (p, base / p, base / p.name):
        if cand.is_file():
            return cand
    return None


def frame_cloud(frame: Frame, override=None) -> np.ndarray | None:
    """The cloud of a frame: ``override`` (a path) if given, else the result's ``source`` read
    as ``warpose infer`` read it. Returns None (and sets ``frame.cloud_note``) where there is
    none; raises InputError for a cloud file that is there but unreadable."""
    d = frame.result
    if override is not None:
        return load_cloud(override, intrinsics=_intrinsics_of(d, Path(override)), depth_scale=float(d.get("depth_scale") or 1000.0))
    src = d.get("source")
    if not src:
        frame.cloud_note = "the result names no source cloud (give --cloud FILE)"
        return None
    p = _source_path(str(src), frame.base)
    if p is None:
        frame.cloud_note = f"its source {src} is not found (give --cloud FILE)"
        return None
    if p.suffix.lower() != ".png":
        return load_cloud(p)
    depth = read_depth_png(p, depth_scale=float(d.get("depth_scale") or 1000.0))
    points = depth_to_points(depth, _intrinsics_of(d, p), source=str(p))
    cfg = d.get("clean_config")
    if cfg:
        known = {f.name for f in fields(CleanConfig)}
        try:
            points = clean_cloud(points, CleanConfig(**{k: v for k, v in cfg.items() if k in known}))
        except (TypeError, ValueError, InputError) as e:
            frame.cloud_note = f"clean-up of {p} failed ({e}); showing the raw cloud"
    return points


def _intrinsics_of(d: dict, image: Path):
    """The intrinsics the result records (``warpose infer`` writes them), else an
    ``intrinsics.json`` beside the image, else the kinect preset."""
    rec = d.get("intrinsics")
    if isinstance(rec, dict):
        try:
            return Intrinsics.from_dict({k: rec[k] for k in ("width", "height", "fx", "fy", "cx", "cy")})
        except (KeyError, InputError, TypeError, ValueError):
            pass
    side = image.parent / "intrinsics.json"
    return load_intrinsics(side if side.is_file() else "kinect")


def _subsample(p: np.ndarray, n: int) -> np.ndarray:
    if len(p) <= n:
        return p
    idx = np.sort(np.random.default_rng(0).choice(len(p), size=n, replace=False))
    return p[idx]


# ----------------------------------------------------------------------- geometry


def capsule_mesh(length: float, radius: float, *, n_theta: int = 20, n_hemi: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float32 and triangles (F, 3) uint32 of a capsule in its link's frame: axis
    +Z, spanning z = 0 to ``length`` [m] (caps included), radius ``radius`` [m]. A zero radius
    gives a thin rod (1 mm) so the link stays visible."""
    ln = max(float(length), 0.0)
    r = float(radius)
    if not (r > 0):
        r = 0.001
    r = min(r, 0.5 * ln) if ln > 0 else r
    a, b = r, max(ln - r, r)  # core segment ends on the axis
    phi = np.concatenate([np.linspace(-np.pi / 2, 0.0, n_hemi + 1), np.linspace(0.0, np.pi / 2, n_hemi + 1)])
    zc = np.concatenate([np.full(n_hemi + 1, a), np.full(n_hemi + 1, b)])
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    ring_r = r * np.cos(phi)
    ring_z = zc + r * np.sin(phi)
    v = np.stack([np.outer(ring_r, np.cos(theta)), np.outer(ring_r, np.sin(theta)),
                  np.repeat(ring_z[:, None], n_theta, 1)], axis=-1).reshape(-1, 3)
    R, T = len(phi), n_theta
    faces = []
    for i in range(R - 1):
        for j in range(T):
            p0, p1 = i * T + j, i * T + (j + 1) % T
            q0, q1 = (i + 1) * T + j, (i + 1) * T + (j + 1) % T
            faces.append((p0, p1, q1))
            faces.append((p0, q1, q0))
    return v.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def frame_camera(cloud, joints, *, fov: float = math.radians(75.0), aspect: float = 1.0, eye=(0.0, 0.0, 0.0)):
    """(position, look_at) of a camera that frames a cloud and a skeleton, or None when there
    is nothing to frame.

    The camera looks at the middle of their bounding box (the cloud's points from its 1st to
    its 99th percentile on each axis, so a few stray points do not shrink the view) from the
    side of ``eye`` (the depth camera's place, the world origin), raised by 15 degrees, from the
    nearest distance at which every such point and every joint lies within the middle 80 % of
    a view of vertical field of view ``fov`` [rad] and width/height ``aspect`` (1: a square,
    which leaves room for the panel beside the scene). Where the box's middle is at ``eye``
    itself it looks from -Y (the front).
    """
    parts = []
    if cloud is not None and len(cloud):
        c = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        c = c[np.all(np.isfinite(c), axis=1)]
        if len(c):
            lo, hi = np.percentile(c, 1, axis=0), np.percentile(c, 99, axis=0)
            c = c[np.all((c >= lo) & (c <= hi), axis=1)]
            parts.append(c[:: max(1, len(c) // 4000)])
    if joints is not None and len(joints):
        j = np.asarray(joints, dtype=np.float64).reshape(-1, 3)
        parts.append(j[np.all(np.isfinite(j), axis=1)])
    pts = np.vstack(parts) if parts else np.zeros((0, 3))
    if not len(pts):
        return None
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    back = np.asarray(eye, dtype=np.float64) - centre
    back[2] = 0.0
    n = float(np.linalg.norm(back))
    back = back / n if n > 1e-9 else np.array([0.0, -1.0, 0.0])
    toward = math.cos(_ELEVATION) * back + np.array([0.0, 0.0, math.sin(_ELEVATION)])  # centre -> camera
    right = np.cross(-toward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -toward)
    rel = pts - centre
    depth = rel @ toward  # toward the camera: a point this much nearer to it than the centre
    tan_v = math.tan(0.5 * fov) * _FILL
    tan_h = tan_v * float(aspect)
    need = np.maximum(np.abs(rel @ up) / tan_v, np.abs(rel @ right) / tan_h) + depth
    distance = max(float(need.max()), 0.1)
    position = centre + distance * toward
    return tuple(float(x) for x in position), tuple(float(x) for x in centre)


def _wxyz_from_z(direction: np.ndarray) -> np.ndarray:
    """The rotation (w, x, y, z) taking +Z onto ``direction``."""
    d = np.asarray(direction, dtype=np.float64)
    n = np.linalg.norm(d)
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = d / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


# ----------------------------------------------------------------------- where it serves

_LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
_GUARD_LOCK = threading.Lock()


def _resolve(host: str, port: int) -> list:
    """``socket.getaddrinfo`` of ``host`` as the server will bind it, within
    ``_RESOLVE_SECONDS`` (a resolver that does not answer is an error, not a wait)."""
    out: dict = {}

    def work():
        try:
            out["infos"] = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except (OSError, UnicodeError) as e:
            out["error"] = e

    t = threading.Thread(target=work, name="warpose-view-resolve", daemon=True)
    t.start()
    t.join(_RESOLVE_SECONDS)
    if t.is_alive():
        raise OptionError(f"--host {host}: cannot resolve it (no answer within {_RESOLVE_SECONDS:g} s)")
    if "error" in out or not out.get("infos"):
        e = out.get("error")
        why = (getattr(e, "strerror", None) or str(e)) if e is not None else "no address"
        raise OptionError(f"--host {host}: no such address or host name ({why})")
    return out["infos"]


def _plain_host(h: str) -> str:
    """A host name or address as a Host header's host part reads (lower case, no brackets;
    an IPv4-mapped IPv6 address as the IPv4 one)."""
    h = str(h).strip().lower().strip("[]").split("%")[0]
    with contextlib.suppress(ValueError):
        ip = ipaddress.ip_address(h)
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return str(ip)
    return h


def _is_loopback(addr: str) -> bool:
    try:
        return ipaddress.ip_address(_plain_host(addr)).is_loopback
    except ValueError:
        return False


def _probe(infos: list, port: int) -> None:
    """Bind (then let go) every address of ``infos`` at ``port``, as the server will; OSError
    where one cannot be bound."""
    seen = set()
    for fam, typ, proto, _, sa in infos:
        if (fam, sa[0]) in seen:
            continue
        seen.add((fam, sa[0]))
        with socket.socket(fam, typ, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            if fam == getattr(socket, "AF_INET6", None) and hasattr(socket, "IPV6_V6ONLY"):
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            s.bind((sa[0], port, *sa[2:]))


def _serve_address(host: str, port: int | None) -> tuple[int, bool]:
    """Check where to serve before the server starts (viser's own start never returns for a
    port out of range or a host it cannot bind): the port to give it, and whether ``host`` is
    loopback only.

    ``port`` None: ``DEFAULT_PORT`` or the next free one; 0: any free port; else exactly that
    port, refused where it is taken.

    Raises:
        OptionError: naming ``--port`` or ``--host``: a port outside 0-65535, a host that does not
            resolve or is no address of this machine, a port in use.
    """
    if not isinstance(host, str) or not host.strip():
        raise OptionError(f"--host: give an address or a host name (0.0.0.0 for every interface), got {host!r}")
    if port is not None and (isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535):
        raise OptionError(f"--port must be 0 to 65535 (0: any free port), got {port!r}")
    infos = _resolve(host, port or 0)
    loopback = all(_is_loopback(sa[0]) for *_, sa in infos)
    for p in [port] if port is not None else range(DEFAULT_PORT, DEFAULT_PORT + _PORT_TRIES):
        try:
            _probe(infos, p)
            return p, loopback
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                if port is None:
                    continue
                raise OptionError(f"--port {p}: {host} port {p} is already in use (give another --port, or 0 for "
                                  "any free one)") from None
            if e.errno == errno.EACCES:
                raise OptionError(f"--port {p}: no permission to serve on it ({e.strerror})") from None
            if e.errno == errno.EADDRNOTAVAIL:
                raise OptionError(f"--host {host}: not an address of this machine ({e.strerror})") from None
            raise OptionError(f"--host {host} --port {p}: cannot serve there ({e.strerror or e})") from None
    raise OptionError(f"--port: ports {DEFAULT_PORT} to {DEFAULT_PORT + _PORT_TRIES - 1} are all in use on {host}; "
                      "give --port (0: any free one)")


def _addressed(value: str, ok: set, port: int, *, origin: bool) -> bool:
    """Whether a Host header (``origin`` False: ``name[:port]``) or an Origin header (``origin``
    True: ``http://name[:port]``) names one of the names ``ok`` at ``port``."""
    try:
        u = urlsplit(value if origin else "//" + value)
        if origin and u.scheme.lower() != "http":
            return False
        if u.path or u.query or u.fragment or u.username is not None or u.password is not None:
            return False
        got = u.port if u.port is not None else 80
        name = u.hostname
    except ValueError:  # a port that is no number, a bad IPv6 literal
        return False
    return name is not None and _plain_host(name) in ok and got == port


def _foreign(headers, local, names) -> str:
    """Why a request is not addressed to this server ("" when it is): its Host must name the
    server's port on a loopback name, the address the connection came in on or one of
    ``names``; so must its Origin, where it has one (browsers send one with every WebSocket)."""
    port = int(local[1])
    ok = {*_LOOPBACK_NAMES, _plain_host(local[0]), *names}
    hosts = headers.get_all("Host")
    if len(hosts) != 1:
        return f"{len(hosts)} Host headers (expected one)"
    if not _addressed(hosts[0], ok, port, origin=False):
        return f"Host {hosts[0]!r} is not this server"
    origins = headers.get_all("Origin")
    if len(origins) > 1:
        return f"{len(origins)} Origin headers"
    if origins and not _addressed(origins[0], ok, port, origin=True):
        return f"Origin {origins[0]!r} is not this server's page"
    return ""


class _Shim:
    """A module seen through: the attributes given, else the module's."""

    def __init__(self, real, **mine):
        self._real = real
        self.__dict__.update(mine)

    def __getattr__(self, name):
        return getattr(self._real, name)


def _guarded_server(host: str, port: int):
    """A ``viser.ViserServer`` on ``host``:``port`` whose every HTTP request and WebSocket
    handshake passes :func:`_foreign` first (HTTP 403 otherwise, before any scene data).

    viser builds its ``websockets`` server inside its own thread (``viser.infra._infra``), with a
    ``process_request`` hook serving its page; while the server starts, that module's
    ``websockets`` is seen through a shim whose ``serve`` wraps that hook. Where viser no longer
    builds its server so, nothing is served (a WarposeError)."""
    import viser
    import viser.infra._infra as infra_mod

    real = getattr(infra_mod, "websockets", None)
    real_serve = getattr(getattr(getattr(real, "asyncio", None), "server", None), "serve", None)
    if real_serve is None:
        raise WarposeError(f"viser {viser.__version__}: cannot check the Host and Origin of requests (its server is "
                           "built otherwise than warpose knows); not serving without that check")
    names = set() if host in ("0.0.0.0", "::") else {_plain_host(host)}
    used = []

    def serve(handler, host_, port_, *args, process_request=None, **kwargs):
        def check(connection, request):
            refusal = _foreign(request.headers, connection.local_address, names)
            if refusal:
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"Forbidden: {refusal}\n")
            return process_request(connection, request) if process_request is not None else None

        used.append(port_)
        return real_serve(handler, host_, port_, *args, process_request=check, **kwargs)

    shim = _Shim(real, asyncio=_Shim(real.asyncio, server=_Shim(real.asyncio.server, serve=serve)))
    with _GUARD_LOCK:
        infra_mod.websockets = shim
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; the command prints the URL
                server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            infra_mod.websockets = real
    if not used:
        server.stop()
        raise WarposeError(f"viser {viser.__version__}: cannot check the Host and Origin of requests (its server did "
                           "not start through the hook warpose wraps); not serving without that check")
    return server


# ----------------------------------------------------------------------- the viewer


class Viewer:
    """A viser server showing ``frames``; :meth:`show` switches frame (the slider calls it).

    Args:
        frames: from :func:`load_frames`.
        host, port: where to serve. ``port`` None: ``DEFAULT_PORT`` (8080) or the next free
            one; 0: any free port; else exactly that port (refused where it is taken).
            :attr:`port` is the one it got. Both are checked before anything is served (see
            :func:`_serve_address`); only requests whose Host and Origin name this server are
            answered.
        clouds: optional cloud files: one for all frames, or one per frame.
        max_points: most cloud points sent per frame.
        log: callable(str) for notes (a frame without cloud).
        warn: callable(str) for warnings (a ``host`` that is not loopback); default
            :func:`warnings.warn` of a :class:`~warpose.errors.WarposeWarning`.

    Raises:
        OptionError: a bad ``port`` or ``host`` (out of range, unresolvable, not this
            machine's, in use), ``clouds`` or ``max_points``.
    """

    def __init__(self, frames: list[Frame], *, host: str = "127.0.0.1", port: int | None = None, clouds=None,
                 max_points: int = MAX_POINTS, log=None, warn=None):
        if not frames:
            raise InputError("nothing to view")
        if clouds:
            clouds = [Path(c) for c in clouds]
            if len(clouds) not in (1, len(frames)):
                raise OptionError(f"--cloud: give one cloud, or one per frame ({len(frames)}), got {len(clouds)}")
            for c in clouds:
                if not c.is_file():
                    raise InputError(f"{c}: cloud file not found")
        if max_points < 1:
            raise OptionError(f"--max-points must be at least 1, got {max_points}")
        self.frames = frames
        self.clouds = clouds or []
        self.max_points = int(max_points)
        self.log = log or (lambda msg: None)
        self._facing = facing
        self._colors = link_colors
        self._lock = threading.Lock()
        self._nodes: dict = {}  # scene name -> handle, of the frame shown
        self._labels: list = []
        self._hyp: list = []
        self._cloud_handle = None
        self.current = -1
        # check every frame's arrays now, so a bad file fails before the server starts
        self._posed = [_posed_frame(f) for f in frames]

        want, loopback = _serve_address(host, port)
        if not loopback:
            (warn or _warn)(f"--host {host} is not a loopback address: the view (the results, their clouds) is served, "
                            "with no password, to every machine that can reach this one"
                            + (f" on port {want}" if want else ""))
        self.server = _guarded_server(host, want)
        self.port = int(self.server.get_port())
        self.host = host
        if want and self.port != want:  # taken between the check and the server's bind: viser moved on
            self.server.stop()
            raise OptionError(f"--port {want}: {host} port {want} is already in use (give another --port, or 0 "
                              "for any free one)")
        self.server.scene.set_up_direction("+z")
        self._framing = None  # (position, look_at) of the first frame's view
        self._gui()
        self.show(0)
        self.server.on_client_connect(self._frame_client)

    # --------------------------------------------------------------- GUI

    def _gui(self):
        gui = self.server.gui
        n = len(self.frames)
        self.info = gui.add_markdown("")
        self.slider = None
        if n > 1:
            self.slider = gui.add_slider("frame", min=1, max=n, step=1, initial_value=1)  # frames as people count
            self.slider.on_update(lambda _: self.show(int(self.slider.value) - 1))
            self.play = gui.add_checkbox("play", False)
            self.fps = gui.add_number("frames per second", 10.0, min=0.5, max=60.0, step=0.5)
            self._player = threading.Thread(target=self._play_loop, daemon=True)
            self._player.start()
        self.show_cloud = gui.add_checkbox("cloud", True)
        self.show_cloud.on_update(lambda _: self._visibility())
        self.show_labels = gui.add_checkbox("joint names", True)
        self.show_labels.on_update(lambda _: self._visibility())
        n_hyp = max(len(f.hypotheses) for f in self.frames)
        self.show_hyp = gui.add_checkbox(f"runner-up hypotheses ({n_hyp} at most)" if n_hyp else
                                         "runner-up hypotheses (none in these results)", n_hyp > 0, disabled=n_hyp == 0)
        self.show_hyp.on_update(lambda _: self._visibility())
        gui.add_markdown("Links by side: **left blue**, **right red**, centre green. A fit with left and right "
                         "swapped explains the cloud as well as the true one: check which side each colour is on.")
        self.controls = gui.add_markdown(CONTROLS_HELP)

    def _play_loop(self):
        while True:
            time.sleep(1.0 / max(float(self.fps.value), 0.5))
            if self.play.value and self.slider is not None:
                self.slider.value = int(self.slider.value) % len(self.frames) + 1  # on_update shows it

    def _visibility(self):
        if self._cloud_handle is not None:
            self._cloud_handle.visible = bool(self.show_cloud.value)
        for h in self._labels:
            h.visible = bool(self.show_labels.value)
        for h in self._hyp:
            h.visible = bool(self.show_hyp.value)

    # --------------------------------------------------------------- frames

    def _cloud(self, i: int):
        fr = self.frames[i]
        if fr.cloud is None and not fr.cloud_note:
            override = (self.clouds[0] if len(self.clouds) == 1 else self.clouds[i]) if self.clouds else None
            try:
                fr.cloud = frame_cloud(fr, override)
            except InputError as e:
                fr.cloud_note = str(e)
            if fr.cloud is not None:
                fr.cloud = _subsample(np.asarray(fr.cloud, dtype=np.float64), self.max_points)
            elif fr.cloud_note:
                self.log(f"{fr.origin}: no cloud: {fr.cloud_note}")
        return fr.cloud

    def show(self, i: int) -> None:
        """Put frame ``i`` in the scene (cloud, capsules, joint names, hypotheses, info)."""
        with self._lock:
            i = int(i)
            if i == self.current:
                return
            first = self.current < 0
            self.current = i
            scene = self.server.scene
            fr = self.frames[i]
            posed = self._posed[i]
            d = fr.result
            cloud = self._cloud(i)
            if cloud is not None and len(cloud):
                self._cloud_handle = scene.add_point_cloud("/cloud", cloud.astype(np.float32), colors=_CLOUD_RGB,
                                                           point_size=0.006, point_shape="circle",
                                                           precision="float32", visible=bool(self.show_cloud.value))
            elif self._cloud_handle is not None:
                self._cloud_handle.remove()
                self._cloud_handle = None
            colors = (np.asarray(self._colors(posed.link_names))[:, :3] * 255).astype(np.uint8)
            # a node whose name the new frame uses again is replaced by adding it anew; the others go
            nodes: dict = {}
            for k, name in enumerate(posed.link_names):
                key = f"/fit/capsules/{k:02d}_{_safe(name)}"
                nodes[key] = self._capsule(key, posed, k, tuple(int(c) for c in colors[k]), None)
            labels = []
            for j, name in enumerate(d.get("joint_names") or []):
                if j < len(posed.joints):
                    key = f"/fit/joints/{j:02d}_{_safe(name)}"
                    nodes[key] = scene.add_label(key, str(name), position=tuple(float(x) for x in posed.joints[j]),
                                                 font_screen_scale=0.8, visible=bool(self.show_labels.value),
                                                 anchor=LABEL_ANCHORS[link_sides([name])[0]])
                    labels.append(nodes[key])
            hyp = []
            for j, (hp, _fit) in enumerate(fr.hypotheses):
                for k, name in enumerate(hp.link_names):
                    key = f"/hypotheses/{j:02d}/{k:02d}_{_safe(name)}"
                    nodes[key] = self._capsule(key, hp, k, _HYPOTHESIS_RGB, 0.3, visible=bool(self.show_hyp.value))
                    hyp.append(nodes[key])
            for key, h in self._nodes.items():
                if key not in nodes:
                    h.remove()
            self._nodes, self._labels, self._hyp = nodes, labels, hyp
            if first:
                self._camera(cloud, posed)
            self.info.content = self._info(i, cloud)

    def _capsule(self, name, posed, k, color, opacity, visible=True):
        o, e, r = posed.origin[k], posed.end[k], float(posed.radius[k])
        v, f = capsule_mesh(float(np.linalg.norm(e - o)), r)
        return self.server.scene.add_mesh_simple(name, v, f, color=color, opacity=opacity, wxyz=_wxyz_from_z(e - o),
                                                 position=tuple(float(x) for x in o), visible=visible)

    def _camera(self, cloud, posed):
        """The first frame's framing as the start of every new client's view (and Reset View's)."""
        cam = self.server.initial_camera
        framed = frame_camera(cloud, posed.joints, fov=float(cam.fov))
        if framed is None:
            return
        self._framing = framed
        cam.position, cam.look_at = framed
        cam.up = (0.0, 0.0, 1.0)

    def _frame_client(self, client) -> None:
        """A new client's own camera set to the framing too (viser calls this once the page has
        reported its camera): the initial camera alone is applied by the page only when its
        messages win a race with the page's own start, which a loaded machine can lose."""
        if self._framing is None:
            return
        position, look_at = self._framing
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = position
            client.camera.look_at = look_at

    def _info(self, i: int, cloud) -> str:
        fr = self.frames[i]
        d = fr.result
        n = len(self.frames)
        parts = [f"**frame {i + 1} of {n}**" if n > 1 else "**result**", _md(fr.origin)]
        fit = d.get("fitness")
        ev = d.get("evals")
        line = f"{_md(d.get('skeleton', '?'))}, {_md(d.get('variant', '?'))}"
        if isinstance(fit, (int, float)) and math.isfinite(fit):
            line += f", fitness {fit:.4f}"
        if isinstance(ev, (int, float)):
            line += f", {ev:.3g} evaluations"
        parts.append(line)
        face = self._facing(self._posed[i])
        if face is not None:
            parts.append("the fit faces the camera" if face == "front" else "the fit has its back to the camera")
        if cloud is not None:
            parts.append(f"cloud: {len(cloud):,} points" + (f" of {d.get('n_points'):,}" if isinstance(d.get("n_points"), int)
                                                             and d.get("n_points") > len(cloud) else ""))
        else:
            parts.append(f"no cloud: {_md(fr.cloud_note)}")
        if fr.hypotheses:
            fits = [f"{x:.4f}" for _, x in fr.hypotheses if x is not None]
            parts.append(f"{len(fr.hypotheses)} runner-up hypotheses" + (f" (fitness {', '.join(fits)})" if fits else ""))
        return "  \n".join(parts)

    @property
    def url(self) -> str:
        host = {"0.0.0.0": "127.0.0.1", "::": "[::1]"}.get(self.host, self.host)
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    def stop(self) -> None:
        self.server.stop()


def _md(text, limit: int = 400) -> str:
    """``text`` (a string from a file, or a path) as a markdown code span on one line, which
    shows it literally: markdown reads no HTML, no emphasis, no link (not even GFM's bare-URL
    links, which character references would not stop) and no character reference inside one.
    The span's backtick fence is longer than any backtick run in the text; line breaks and
    control characters become spaces."""
    t = " ".join("".join(" " if (ord(ch) < 32 or 127 <= ord(ch) < 160) else ch for ch in str(text)).split())
    if len(t) > limit:
        t = t[:limit] + "\u2026"
    run = longest = 0
    for ch in t:
        run = run + 1 if ch == "`" else 0
        longest = max(longest, run)
    fence = "`" * (longest + 1)
    return f"{fence} {t} {fence}"  # one space each side, which markdown strips


def _safe(name) -> str:
    return "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in str(name))


def serve(target, *, host: str = "127.0.0.1", port: int | None = None, clouds=None, max_points: int = MAX_POINTS,
          log=None, warn=None) -> Viewer:
    """Load ``target`` (a result file, a folder of results or a ``.jsonl`` track), check it, and
    start the viewer; returns the running :class:`Viewer` (its :attr:`~Viewer.url`). ``port``,
    ``log`` and ``warn`` as :class:`Viewer` takes them (``warn`` also for what
    :func:`load_frames` leaves out)."""
    frames = load_frames(target, warn=warn)
    return Viewer(frames, host=host, port=port, clouds=clouds, max_points=max_points, log=log, warn=warn)
