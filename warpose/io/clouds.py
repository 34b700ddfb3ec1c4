"""Point clouds: their validation, and the PLY, PCD, XYZ and NPY files they come in.

Points in files are taken as **already in warpose's world frame** (Z up, meters); no
conversion is applied to them. PLY and XYZ are read and written here; PCD goes through open3d
(imported at the top of the functions that need it) after a check of its header.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry64 import cloud_sigma
from .files import atomic_write, existing_file

__all__ = ["POINT_CLOUD_EXTENSIONS", "MIN_SPREAD", "validate_points", "validate_cloud", "validate_cloud_sigma",
           "check_spread", "read_point_cloud", "write_point_cloud"]

#: File extensions :func:`read_point_cloud` understands (lower case, with the dot).
POINT_CLOUD_EXTENSIONS = (".ply", ".pcd", ".xyz", ".npy")


def validate_points(points, *, source: str = "points") -> np.ndarray:
    """Check that ``points`` is a usable point set and return it as a float64 (N, 3) copy.

    Args:
        points: array-like of shape (N, 3) [m].
        source: name of the input used in error messages.

    Returns:
        (N, 3) float64 C-contiguous copy.

    Raises:
        InputError: not numeric, not shape (N, 3), no point, or any non-finite coordinate
            (the message counts the non-finite points).
    """
    try:
        a = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{source}: points are not a numeric (N, 3) array ({e})") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{source}: points must have shape (N, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise InputError(f"{source}: contains no points")
    bad = int(np.count_nonzero(~np.isfinite(a).all(axis=1)))
    if bad:
        raise InputError(f"{source}: contains {bad} non-finite points (NaN or inf) of {a.shape[0]}")
    return np.ascontiguousarray(a)


#: Smallest spread of a cloud [m] (sigma of Eq. 1): below it the float32 kernels cannot tell points apart.
MIN_SPREAD = 1e-6


def _distinct_lower_bound(a32: np.ndarray) -> int:
    """A lower bound of the distinct rows of an (N, 3) float32 array, in a 1-D sort: the
    number of distinct 64-bit hashes of the rows' bits (equal rows hash equal; a collision of
    two different rows only lowers the count)."""
    bits = np.ascontiguousarray(a32 + np.float32(0.0)).view(np.uint32).astype(np.uint64)  # +0: -0.0 == 0.0
    h = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
    h ^= bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F) + (h >> np.uint64(29))
    h ^= bits[:, 2] * np.uint64(0x165667B19E3779F9) + (h >> np.uint64(31))
    return len(np.unique(h))


def _surely_distinct(a32: np.ndarray, need: int) -> bool:
    """Whether the rows of ``a32`` (N, 3) float32 surely hold ``need`` distinct points, from
    the hashes of evenly spaced samples of growing size (4 need or 1024 rows, then 8 times
    more, up to the whole cloud), stopping at the first that has enough: a sample's distinct
    hashes bound the whole cloud's distinct rows from below. False: not shown (it may still
    hold them)."""
    n = len(a32)
    m = min(n, max(4 * need, 1024))
    while True:
        sample = a32 if m >= n else a32[:: n // m][:m]
        if _distinct_lower_bound(sample) >= need:
            return True
        if m >= n:
            return False
        m = min(n, 8 * m)


def check_spread(points: np.ndarray, *, min_distinct: int = 1, source: str = "points") -> float:
    """Refuse a degenerate cloud: coordinates beyond float32 (the kernels' precision), fewer
    than ``min_distinct`` distinct points in float32, or a spread (sigma of Eq. 1, the RMS
    distance to the centroid) below :data:`MIN_SPREAD`. Returns that sigma [m].

    The distinct points are counted on samples with an early exit (:func:`_surely_distinct`),
    the exact row sort of the whole cloud only where the samples do not show enough.

    Raises:
        InputError: naming the input and the reason.
    """
    a = np.asarray(points, dtype=np.float64)
    with np.errstate(over="ignore"):
        a32 = a.astype(np.float32)
    if not np.isfinite(a32).all():
        raise InputError(f"{source}: coordinates beyond {float(np.finfo(np.float32).max):.3g} m, outside float32")
    if min_distinct > 1 and not _surely_distinct(a32, min_distinct):
        distinct = len(np.unique(a32, axis=0))  # exact (a row sort): only for a cloud that may fail
    else:
        distinct = min_distinct
    if distinct < min_distinct:
        raise InputError(f"{source}: only {distinct} distinct point(s) of {len(a)}; the search needs at least "
                         f"{min_distinct} (a degenerate cloud)")
    sigma = cloud_sigma(a)
    if not sigma >= MIN_SPREAD:
        raise InputError(f"{source}: the points spread {sigma:.3g} m around their centroid, less than {MIN_SPREAD:g} m "
                         "(a degenerate cloud: Eq. 1 divides by this spread)")
    return sigma


def validate_cloud(points, *, min_points: int = 1, source: str = "points") -> np.ndarray:
    """Check a cloud: an (N, 3) array of finite numbers with at least ``min_points`` points;
    for ``min_points`` > 1 (a cloud to search) also as many distinct points and a spread of
    at least :data:`MIN_SPREAD` (:func:`check_spread`).

    Raises:
        InputError: naming ``source`` and the reason.
    """
    return _validate(points, min_points, source)[0]


def validate_cloud_sigma(points, *, min_points: int = 1, source: str = "points") -> tuple[np.ndarray, float]:
    """:func:`validate_cloud` and the cloud's sigma of Eq. 1 [m] (:func:`~warpose.geometry64.cloud_sigma`),
    computed once: the search and the results take it from here.

    Raises:
        InputError: naming ``source`` and the reason.
    """
    p, sigma = _validate(points, min_points, source)
    return p, (cloud_sigma(p) if sigma is None else sigma)


def _validate(points, min_points: int, source: str) -> tuple[np.ndarray, float | None]:
    p = validate_points(points, source=source)
    if len(p) < min_points:
        raise InputError(f"{source}: {len(p)} points, fewer than the {min_points} a predictor needs")
    sigma = None
    if min_points > 1:  # a cloud to search: refuse degenerate ones (too few distinct points, no spread)
        sigma = check_spread(p, min_distinct=min_points, source=source)
    return p, sigma


def _count_data_lines(p: Path, offset: int) -> int:
    with open(p, "rb") as fh:
        fh.seek(offset)
        return sum(1 for line in fh if line.strip())


_PLY_DTYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _header_lines(p: Path, kind: str, last: str, missing: str) -> tuple[list[str], int, bool]:
    """The ASCII header of a PLY or PCD file: its lines (stripped) up to and including the first
    whose first word is ``last`` (case-insensitive), the offset of the byte after that line, and
    whether a newline ends it. One reader of both formats' headers (the first 64 KiB).

    Raises:
        InputError: the file cannot be read, its header is not ASCII text, or it has no ``last``
            line (``missing`` says what is missing).
    """
    try:
        with open(p, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError as e:
        raise InputError(f"{p}: cannot read point cloud ({e})") from None
    pieces = head.split(b"\n")
    lines, offset = [], 0
    for i, raw in enumerate(pieces):
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise InputError(f"{p}: corrupt {kind} file (header is not ASCII text)") from None
        offset += len(raw) + 1
        lines.append(line)
        if line.split()[:1] and line.split()[0].lower() == last.lower():
            return lines, offset, i < len(pieces) - 1
    raise InputError(f"{p}: corrupt {kind} file ({missing})")

def _ply_header(p: Path) -> dict:
    """Parse a PLY header: ``format``, ``elements`` (a list of ``[name, count, properties]``,
    each property ``(name, type)`` or ``(name, ("list", count type, item type))``) and
    ``offset`` (the first data byte). InputError for anything that is no valid PLY header."""
    try:
        with open(p, "rb") as fh:
            signature = fh.read(3)
    except OSError as e:
        raise InputError(f"{p}: cannot read point cloud ({e})") from None
    if signature != b"ply":
        raise InputError(f"{p}: corrupt PLY file (missing 'ply' header)")
    lines, offset, terminated = _header_lines(p, "PLY", "end_header", "no end_header line")
    if not terminated:
        raise InputError(f"{p}: corrupt PLY file (end_header line not terminated)")
    lines = lines[:-1]
    fmt = None
    elements: list[list] = []
    try:
        for line in lines[1:]:
            tok = line.split()
            if not tok or tok[0] in ("comment", "obj_info"):
                continue
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                count = int(tok[2])
                if count < 0:
                    raise ValueError(f"element {tok[1]!r} has a negative count {count}")
                elements.append([tok[1], count, []])
            elif tok[0] == "property":
                if not elements:
                    raise ValueError("a property before any element")
                if tok[1] == "list":
                    if tok[2] not in _PLY_DTYPES or tok[3] not in _PLY_DTYPES:
                        raise ValueError(f"unknown list property types {tok[2]!r}, {tok[3]!r}")
                    elements[-1][2].append((tok[4], ("list", tok[2], tok[3])))
                elif tok[1] in _PLY_DTYPES:
                    elements[-1][2].append((tok[2], tok[1]))
                else:
                    raise ValueError(f"unknown property type {tok[1]!r}")
            else:
                raise ValueError(f"unknown header line {line[:40]!r}")
    except (IndexError, ValueError) as e:
        raise InputError(f"{p}: corrupt PLY header ({e})") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"{p}: corrupt PLY header (format {fmt!r})")
    names = [el[0] for el in elements]
    if "vertex" not in names:
        raise InputError(f"{p}: PLY file has no vertex element")
    vertex = elements[names.index("vertex")]
    if vertex[1] <= 0:
        raise InputError(f"{p}: PLY file holds no points (vertex count {vertex[1]})")
    if not {"x", "y", "z"} <= {name for name, _ in vertex[2]}:
        raise InputError(f"{p}: PLY vertices have no x, y, z properties")
    return {"format": fmt, "elements": elements, "offset": offset}


def _read_ply(p: Path) -> np.ndarray:
    """The vertices' x, y, z of a PLY file, read from its own header.

    ASCII files and binary files whose elements up to the vertices have fixed-size rows are
    read here (every vertex parsed, so a token such as ``inf`` or ``nan`` is found and counted
    as a non-finite point); other binary layouts (list properties before or in the vertex
    element) are read with open3d, whose result is checked against the header's vertex count.
    """
    h = _ply_header(p)
    fmt, elements, offset = h["format"], h["elements"], h["offset"]
    iv = [el[0] for el in elements].index("vertex")
    vertex = elements[iv]
    n = vertex[1]
    props = vertex[2]
    if fmt == "ascii":
        return _read_ply_ascii(p, offset, elements, iv)
    end = "<" if fmt == "binary_little_endian" else ">"
    if all(isinstance(t, str) for el in elements[: iv + 1] for _, t in el[2]):
        skip = sum(el[1] * sum(np.dtype(_PLY_DTYPES[t]).itemsize for _, t in el[2]) for el in elements[:iv])
        dtype = np.dtype([(f"p{i}_{name}", end + _PLY_DTYPES[t]) for i, (name, t) in enumerate(props)])
        try:
            size = p.stat().st_size
            have = size - offset - skip
            if have < n * dtype.itemsize:
                raise InputError(
                    f"{p}: truncated PLY file ({max(have, 0)} bytes of vertex data, {n * dtype.itemsize} needed for {n} vertices)")
            with open(p, "rb") as fh:
                fh.seek(offset + skip)
                rows = np.fromfile(fh, dtype=dtype, count=n)
        except OSError as e:
            raise InputError(f"{p}: cannot read point cloud ({e})") from None
        if len(rows) != n:
            raise InputError(f"{p}: truncated PLY file ({len(rows)} of {n} vertices)")
        cols = {name: f"p{i}_{name}" for i, (name, _) in reversed(list(enumerate(props)))}
        return np.stack([rows[cols[c]].astype(np.float64) for c in "xyz"], axis=1)
    pts = _o3d_read(p, "PLY")
    if pts.shape[0] != n:
        raise InputError(f"{p}: PLY file declares {n} vertices but {pts.shape[0]} could be read (corrupt or truncated)")
    return pts


def _read_ply_ascii(p: Path, offset: int, elements: list, iv: int) -> np.ndarray:
    """x, y, z of the vertex lines of an ASCII PLY (elements before the vertices skipped, one line each)."""
    n = elements[iv][1]
    props = elements[iv][2]
    before = sum(el[1] for el in elements[:iv])
    try:
        with open(p, "rb") as fh:
            fh.seek(offset)
            rows = []
            for line in fh:
                if not line.strip():
                    continue
                if before:
                    before -= 1
                    continue
                rows.append(line)
                if len(rows) == n:
                    break
    except OSError as e:
        raise InputError(f"{p}: cannot read point cloud ({e})") from None
    if len(rows) < n:
        raise InputError(f"{p}: truncated PLY file ({len(rows)} data lines, {n} vertices declared)")
    want = [next(i for i, (name, _) in enumerate(props) if name == c) for c in "xyz"]
    out = np.empty((n, 3), dtype=np.float64)
    plain = all(isinstance(t, str) for _, t in props)
    for k, line in enumerate(rows):
        tok = line.split()
        if plain:
            cols = tok
        else:  # walk the properties: a list property is a count followed by that many items
            cols, i = [], 0
            try:
                for _, t in props:
                    if isinstance(t, str):
                        cols.append(tok[i])
                        i += 1
                    else:
                        m = int(tok[i])
                        cols.append(None)
                        i += 1 + m
            except (IndexError, ValueError):
                raise InputError(f"{p}: vertex {k} has a malformed list property: {line.strip()[:60]!r}") from None
        try:
            out[k] = [float(cols[i]) for i in want]
        except (IndexError, ValueError, TypeError):
            raise InputError(f"{p}: vertex {k} is not {len(props)} numbers: {line.strip()[:60]!r}") from None
    return out


def _check_pcd(p: Path) -> None:
    """Parse a PCD header and check the data is all there (open3d returns garbage for short ASCII data)."""
    try:
        size = p.stat().st_size
    except OSError as e:
        raise InputError(f"{p}: cannot read point cloud ({e})") from None
    lines, offset, _ = _header_lines(p, "PCD", "DATA", "no DATA header line")
    fields: dict[str, list[str]] = {}
    for line in lines:
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        fields[tok[0].upper()] = tok[1:]
    try:
        names = fields["FIELDS"]
        data = fields["DATA"][0].lower()
        if "POINTS" in fields:
            n = int(fields["POINTS"][0])
        else:
            n = int(fields["WIDTH"][0]) * int(fields["HEIGHT"][0])
        sizes = [int(v) for v in fields.get("SIZE", [])]
        counts = [int(v) for v in fields.get("COUNT", ["1"] * len(names))]
    except KeyError as e:
        raise InputError(f"{p}: corrupt PCD header (no {e.args[0]} line)") from None
    except (IndexError, ValueError) as e:
        raise InputError(f"{p}: corrupt PCD header ({e})") from None
    if not {"x", "y", "z"} <= set(names):
        raise InputError(f"{p}: PCD file has no x, y, z fields")
    if n <= 0:
        raise InputError(f"{p}: PCD file holds no points (POINTS {n})")
    if data == "ascii":
        have = _count_data_lines(p, offset)
        if have < n:
            raise InputError(f"{p}: truncated PCD file ({have} data lines, {n} points declared)")
    elif data == "binary" and len(sizes) == len(names) == len(counts):
        need = n * sum(a * b for a, b in zip(sizes, counts))
        if size - offset < need:
            raise InputError(f"{p}: truncated PCD file ({size - offset} bytes of data, {need} needed for {n} points)")
    elif data not in ("binary", "binary_compressed"):
        raise InputError(f"{p}: corrupt PCD header (DATA {data!r})")


def _o3d_read(p: Path, kind: str) -> np.ndarray:
    import open3d as o3d  # lazy: optional dependency

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pc = o3d.io.read_point_cloud(
            str(p), format=kind.lower(), remove_nan_points=False, remove_infinite_points=False
        )
    pts = np.asarray(pc.points, dtype=np.float64)
    if pts.shape[0] == 0:
        raise InputError(f"{p}: {kind} file holds no points (file is empty or corrupt)")
    return pts.reshape(-1, 3)


def read_point_cloud(path) -> np.ndarray:
    """Read a point-cloud file; its points are taken as already in warpose's world frame.

    Formats, by extension (case-insensitive):

    * ``.ply``: read from its own header (ASCII, binary little- or big-endian; open3d only for
      binary layouts with list properties before or in the vertex element), every vertex
      checked against the declared count;
    * ``.pcd``: read with open3d (``open3d.io.read_point_cloud``) after a check of its header;
    * ``.xyz``: whitespace-separated text, one point per line, the first 3 columns are x y z
      (more columns are ignored; ``#`` starts a comment);
    * ``.npy``: a NumPy (N, 3) array.

    No frame conversion is applied: the points must already be Z-up world coordinates [m].

    Args:
        path: the file.

    Returns:
        (N, 3) float64 world points [m].

    Raises:
        InputError: missing file, unknown extension, corrupt or empty file, or non-finite
            points (the message says how many). The message names the file.
    """
    p = existing_file(path, "point cloud")
    ext = p.suffix.lower()
    if ext not in POINT_CLOUD_EXTENSIONS:
        raise InputError(
            f"{p}: unknown point-cloud extension {p.suffix!r}; expected one of {', '.join(POINT_CLOUD_EXTENSIONS)}"
        )
    if ext == ".ply":
        pts = _read_ply(p)
    elif ext == ".pcd":
        # open3d does not raise on bad files: it returns an empty cloud, or for short data
        # uninitialised memory, so check the header and the data size first.
        _check_pcd(p)
        pts = _o3d_read(p, "PCD")
    elif ext == ".xyz":
        pts = _read_xyz(p)
    else:  # .npy
        try:
            pts = np.load(p, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise InputError(f"{p}: corrupt NPY file ({e})") from None
    return validate_points(pts, source=str(p))


def _read_xyz(p: Path) -> np.ndarray:
    rows = []
    try:
        with open(p, "r", encoding="utf-8") as fh:
            for lineno, line in enumerate(fh, 1):
                text = line.split("#", 1)[0].split()
                if not text:
                    continue
                if len(text) < 3:
                    raise InputError(f"{p}: line {lineno} has {len(text)} column(s); an XYZ line needs x y z")
                try:
                    rows.append((float(text[0]), float(text[1]), float(text[2])))
                except ValueError:
                    raise InputError(f"{p}: line {lineno} is not numeric: {line.strip()[:60]!r}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: corrupt XYZ file (not text)") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read point cloud ({e})") from None
    if not rows:
        raise InputError(f"{p}: XYZ file holds no points")
    return np.asarray(rows, dtype=np.float64)


def _write_ply(tmp: str, pts: np.ndarray) -> None:
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by warpose (world frame: Z up, meters)\n"
        f"element vertex {pts.shape[0]}\nproperty double x\nproperty double y\nproperty double z\nend_header\n"
    ).encode("ascii")
    with open(tmp, "wb") as fh:
        fh.write(header)
        fh.write(np.ascontiguousarray(pts, dtype="<f8").tobytes())


def _write_xyz(tmp: str, pts: np.ndarray) -> None:
    np.savetxt(tmp, pts, fmt="%.17g", delimiter=" ")


def _write_pcd(tmp: str, pts: np.ndarray) -> None:
    import open3d as o3d  # lazy: optional dependency

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        ok = o3d.io.write_point_cloud(tmp, pc, write_ascii=False)
    if not ok:
        raise OSError("open3d could not write the PCD file")


def write_point_cloud(path, points) -> Path:
    """Write world-frame points to a file, atomically (temporary file + ``os.replace``).

    Format by extension: ``.ply`` (binary little-endian, float64 x y z, own writer),
    ``.xyz`` (text, ``x y z`` per line, full float64 precision), ``.pcd`` (binary, via
    open3d; PCD stores float32) or ``.npy``.

    Args:
        path: the file to write.
        points: (N, 3) finite points [m], N >= 1.

    Returns:
        The written path.

    Raises:
        InputError: bad points (see :func:`validate_points`), unknown extension, or the file
            cannot be written.
    """
    p = Path(path)
    pts = validate_points(points, source=f"{p}: points to write")
    ext = p.suffix.lower()
    writers = {
        ".ply": _write_ply,
        ".xyz": _write_xyz,
        ".pcd": _write_pcd,
        ".npy": lambda tmp, a: np.save(tmp, a, allow_pickle=False),
    }
    if ext not in writers:
        raise InputError(
            f"{p}: unknown point-cloud extension {p.suffix!r}; expected one of {', '.join(POINT_CLOUD_EXTENSIONS)}"
        )
    writer = writers[ext]
    # open3d and np.save pick the format / append a suffix from the name: keep the real extension last.
    suffix = f".tmp{ext}" if ext in (".pcd", ".npy") else ".tmp"
    return atomic_write(p, lambda tmp: writer(tmp, pts), "point cloud", suffix=suffix)
