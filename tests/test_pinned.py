"""One fixed-seed inference pinned: the result JSON of ``warpose infer`` (a point cloud and a
depth PNG, both made here with NumPy alone) must equal the pinned one in
``tests/data/pinned_infer.json``, field by field, except the fields that legitimately vary from
run to run or machine to machine (``seconds``, ``device``; paths in the test's temporary
folder, such as ``source``, are compared from that folder on).

So a refactor cannot change results silently. A deliberate change of the search (or of the
clean-up, or of how inputs are read) changes the pin: rerun with ``WARPOSE_REPIN=1`` to rewrite
``tests/data/pinned_infer.json`` and commit it with the change that moved it, saying why.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("PIL", reason="Pillow reads depth PNGs")
pytest.importorskip("open3d", reason="the depth PNG's clean-up uses open3d")

from warpose import cli  # noqa: E402

PIN = Path(__file__).resolve().parent / "data" / "pinned_infer.json"
VARIES = ("seconds", "device")
ARGS = ["--skeleton", "spider", "--budget", "3e5", "--population", "16", "--device", "cpu", "--seed", "11",
        "--no-picture", "--no-usd", "--quiet"]
INTRINSICS = {"width": 80, "height": 60, "fx": 73.7, "fy": 67.4, "cx": 39.5, "cy": 29.5}


def _cloud() -> np.ndarray:
    """A spider-like cloud [m]: a ball and four legs of points, 0.7 m in front of the camera."""
    rng = np.random.default_rng(20261216)
    u = rng.normal(size=(120, 3))
    body = 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True)
    legs = []
    for k in range(4):
        a = k * math.pi / 2 + 0.4
        t = rng.uniform(0.0, 1.0, size=(40, 1))
        tip = np.array([0.18 * math.cos(a), 0.18 * math.sin(a), -0.06])
        legs.append(t * tip + rng.normal(scale=0.008, size=(40, 3)))
    return np.concatenate([body] + legs) + [0.0, 0.7, 0.0]


def _depth() -> np.ndarray:
    """(60, 80) depth [m] of three balls, the rest empty: the camera looks along +Y (world), so
    the depth is world y; pixel (u, v) sees camera-frame (x, y) = ((u - cx) z / fx, (v - cy) z / fy)."""
    h, w = INTRINSICS["height"], INTRINSICS["width"]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dx = (u - INTRINSICS["cx"]) / INTRINSICS["fx"]
    dy = (v - INTRINSICS["cy"]) / INTRINSICS["fy"]
    depth = np.zeros((h, w))
    for cx, cy, cz, r in ((0.0, 0.0, 0.8, 0.08), (0.12, 0.06, 0.82, 0.05), (-0.1, 0.08, 0.78, 0.05)):
        # ray t * (dx, dy, 1) against the ball at camera-frame (cx, cy, cz)
        a = dx * dx + dy * dy + 1.0
        b = -2.0 * (dx * cx + dy * cy + cz)
        c = cx * cx + cy * cy + cz * cz - r * r
        disc = b * b - 4 * a * c
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a), 0.0)
        hit = (disc >= 0) & (t > 0) & ((depth == 0) | (t < depth))
        depth[hit] = t[hit]
    return depth


def _run(tmp_path: Path) -> dict:
    from warpose import io as wio

    inputs = tmp_path / "in"
    inputs.mkdir()
    np.save(inputs / "cloud.npy", _cloud())
    wio.write_depth_png(inputs / "frame.png", _depth())
    (inputs / "intrinsics.json").write_text(json.dumps(INTRINSICS))
    out = tmp_path / "out"
    assert cli.main(["infer", str(inputs), *ARGS, "--out", str(out)]) == 0
    return {name: json.loads((out / f"{name}_result.json").read_text()) for name in ("cloud", "frame")}


def _comparable(d, tmp: str):
    """The JSON without the fields that vary, paths in the test's folder written from ``<tmp>``."""
    if isinstance(d, dict):
        return {k: _comparable(v, tmp) for k, v in d.items() if k not in VARIES}
    if isinstance(d, list):
        return [_comparable(v, tmp) for v in d]
    return d.replace(tmp, "<tmp>") if isinstance(d, str) else d


def _equal(a, b, where: str = "") -> list[str]:
    """Where two JSON values differ (floats to 1e-9 relative: the last bits of a float32 search
    on another CPU's code generation may differ, a change of the search differs far more)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            return [f"{where}: keys {list(a)} != {list(b)}"]
        return [m for k in a for m in _equal(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items != {len(b)}"]
        return [m for i, (x, y) in enumerate(zip(a, b)) for m in _equal(x, y, f"{where}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            return []
        return [f"{where}: {a!r} != {b!r}"]
    return [] if a == b and type(a) is type(b) else [f"{where}: {a!r} != {b!r}"]


def test_a_fixed_seed_inference_gives_the_pinned_result_json(tmp_path):
    """The result JSON of a fixed-seed ``warpose infer`` (keys in order, every value) is the pinned one."""
    got = {name: _comparable(d, str(tmp_path)) for name, d in _run(tmp_path).items()}
    if os.environ.get("WARPOSE_REPIN"):
        PIN.write_text(json.dumps(got, indent=1) + "\n")
    want = json.loads(PIN.read_text())
    diffs = [m for name in want for m in _equal(got.get(name), want[name], name)]
    assert not diffs, "the result differs from tests/data/pinned_infer.json:\n" + "\n".join(diffs[:20])
    assert got["frame"]["clean_config"] is not None and got["cloud"]["clean_config"] is None  # both paths ran
