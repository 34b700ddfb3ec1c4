"""warpose.io: depth PNGs, point-cloud files, back-projection into the Z-up world frame, bad inputs."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

from warpose import io as wio
from warpose.camera import INTRINSICS_PRESETS, Intrinsics, camera_to_world
from warpose.errors import InputError, OptionError
from warpose.io.files import process_umask

# A small camera: 8 x 6 pixels, different focal lengths, non-integer principal point.
SMALL = Intrinsics(8, 6, 10.0, 12.0, 3.5, 2.5)


def _save_png(path: Path, array: np.ndarray) -> Path:
    from PIL import Image

    Image.fromarray(array).save(path, format="PNG")
    return path


def _raw_depth(rng) -> np.ndarray:
    raw = rng.integers(500, 6000, size=(SMALL.height, SMALL.width)).astype(np.uint16)
    raw[1, 2] = 0  # invalid pixels
    raw[4, 7] = 0
    return raw


# ---------------------------------------------------------------------------------------------
# depth images and back-projection
# ---------------------------------------------------------------------------------------------


def test_depth_png_round_trips_to_points_matching_hand_pinhole_back_projection(tmp_path, rng):
    raw = _raw_depth(rng)
    raw[0, 0], raw[5, 7], raw[2, 3] = 1500, 2500, 4000
    png = _save_png(tmp_path / "depth.png", raw)

    depth = wio.read_depth_png(png)
    assert depth.shape == (6, 8) and depth.dtype == np.float64
    np.testing.assert_allclose(depth, raw / 1000.0)
    assert depth[1, 2] == 0.0 and depth[4, 7] == 0.0

    points, (rows, cols) = wio.depth_to_points(depth, SMALL, return_pixels=True)
    assert points.shape == (6 * 8 - 2, 3) and points.dtype == np.float64
    assert not np.any((rows == 1) & (cols == 2)) and not np.any((rows == 4) & (cols == 7))

    def point_of(r, c):
        (i,) = np.nonzero((rows == r) & (cols == c))[0]
        return points[i]

    # By hand: x_cam = (u - cx) z / fx, y_cam = (v - cy) z / fy, world = (x_cam, z, -y_cam).
    # pixel (row 0, col 0), z = 1.5: x = -3.5 * 1.5 / 10 = -0.525, y = -2.5 * 1.5 / 12 = -0.3125
    np.testing.assert_allclose(point_of(0, 0), [-0.525, 1.5, 0.3125], atol=1e-12)
    # pixel (row 5, col 7), z = 2.5: x = 3.5 * 2.5 / 10 = 0.875, y = 2.5 * 2.5 / 12 = 0.5208333
    np.testing.assert_allclose(point_of(5, 7), [0.875, 2.5, -2.5 * 2.5 / 12.0], atol=1e-12)
    # pixel (row 2, col 3), z = 4.0: x = -0.5 * 4 / 10 = -0.2, y = -0.5 * 4 / 12
    np.testing.assert_allclose(point_of(2, 3), [-0.2, 4.0, 0.5 * 4.0 / 12.0], atol=1e-12)

    # Without return_pixels the same points come back; load_cloud on the PNG gives them too.
    np.testing.assert_array_equal(wio.depth_to_points(depth, SMALL), points)
    np.testing.assert_array_equal(wio.load_cloud(png, intrinsics=SMALL), points)


def test_camera_to_world_orientation_ahead_is_plus_y_above_is_plus_z_right_is_plus_x():
    intr = Intrinsics(5, 5, 100.0, 100.0, 2.0, 2.0)  # principal point exactly on pixel (2, 2)
    depth = np.zeros((5, 5))
    depth[2, 2] = 2.0  # straight ahead
    depth[0, 2] = 2.0  # above the centre (smaller row)
    depth[2, 4] = 2.0  # right of the centre (larger column)
    pts, (rows, cols) = wio.depth_to_points(depth, intr, return_pixels=True)
    by_pixel = {(int(r), int(c)): p for r, c, p in zip(rows, cols, pts)}
    np.testing.assert_allclose(by_pixel[(2, 2)], [0.0, 2.0, 0.0], atol=1e-12)
    above = by_pixel[(0, 2)]
    assert above[2] > 0 and abs(above[0]) < 1e-12 and above[1] == pytest.approx(2.0)
    right = by_pixel[(2, 4)]
    assert right[0] > 0 and abs(right[2]) < 1e-12
    # and it is exactly camera_to_world of the camera-frame point
    np.testing.assert_allclose(above, camera_to_world(np.array([[0.0, -2 * 2.0 / 100.0, 2.0]]))[0])


def test_depth_to_points_depth_limits_and_pixel_stride_select_pixels(rng):
    depth = _raw_depth(rng) / 1000.0
    pts, (rows, cols) = wio.depth_to_points(depth, SMALL, min_depth=1.0, max_depth=4.0, return_pixels=True)
    z = depth[rows, cols]
    assert np.all((z >= 1.0) & (z <= 4.0))
    assert len(pts) == np.count_nonzero((depth >= 1.0) & (depth <= 4.0))
    np.testing.assert_allclose(pts[:, 1], z)  # world y is the camera depth

    _, (rows2, cols2) = wio.depth_to_points(depth, SMALL, pixel_stride=2, return_pixels=True)
    assert np.all(rows2 % 2 == 0) and np.all(cols2 % 2 == 0)
    assert len(rows2) == np.count_nonzero(depth[::2, ::2] > 0)


def test_depth_to_points_rejects_size_mismatch_empty_range_and_bad_options(rng):
    depth = _raw_depth(rng) / 1000.0
    with pytest.raises(InputError, match="intrinsics"):
        wio.depth_to_points(depth, "kinect")
    with pytest.raises(InputError, match="no valid depth"):
        wio.depth_to_points(depth, SMALL, min_depth=10.0, max_depth=20.0)
    with pytest.raises(OptionError):
        wio.depth_to_points(depth, SMALL, pixel_stride=0)
    with pytest.raises(OptionError):
        wio.depth_to_points(depth, SMALL, min_depth=3.0, max_depth=2.0)


def test_depth_scale_divides_raw_values_and_must_be_positive(tmp_path, rng):
    raw = _raw_depth(rng)
    png = _save_png(tmp_path / "tum.png", raw)
    np.testing.assert_allclose(wio.read_depth_png(png, depth_scale=5000.0), raw / 5000.0)
    for bad in (0.0, -1000.0, float("nan"), float("inf")):
        with pytest.raises(OptionError, match="depth_scale"):
            wio.read_depth_png(png, depth_scale=bad)
        with pytest.raises(OptionError, match="depth_scale"):
            wio.write_depth_png(tmp_path / "x.png", raw / 1000.0, depth_scale=bad)


def test_write_depth_png_rounds_clips_and_keeps_invalid_zero(tmp_path):
    from PIL import Image

    depth = np.array([[0.0, 1.0004, 1.0006, 70.0], [np.nan, -1.0, np.inf, 2.5]])
    out = wio.write_depth_png(tmp_path / "out.png", depth)
    with Image.open(out) as img:
        assert img.mode.startswith("I;16")
        raw = np.asarray(img)
    np.testing.assert_array_equal(raw, [[0, 1000, 1001, 65535], [0, 0, 0, 2500]])
    back = wio.read_depth_png(out)
    np.testing.assert_allclose(back, [[0.0, 1.0, 1.001, 65.535], [0.0, 0.0, 0.0, 2.5]])


def test_kinect_preset_depth_image_gives_points_in_front_of_camera(tmp_path):
    k = INTRINSICS_PRESETS["kinect"]
    raw = np.full((k.height, k.width), 2000, dtype=np.uint16)
    png = _save_png(tmp_path / "wall.png", raw)
    pts = wio.load_cloud(png, pixel_stride=8)
    assert pts.shape == (len(range(0, 480, 8)) * len(range(0, 640, 8)), 3)
    np.testing.assert_allclose(pts[:, 1], 2.0)
    assert pts[:, 0].min() < -1.0 and pts[:, 0].max() > 1.0  # ~57 degrees wide at 2 m
    assert pts[:, 2].min() < -0.7 and pts[:, 2].max() > 0.7


# ---------------------------------------------------------------------------------------------
# point-cloud files
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".ply", ".xyz", ".npy", ".pcd"])
def test_write_point_cloud_then_read_point_cloud_returns_same_points(tmp_path, rng, ext):
    pts = rng.normal(size=(200, 3)) * [1.0, 2.0, 0.5] + [0.0, 2.5, 0.8]
    path = wio.write_point_cloud(tmp_path / f"cloud{ext}", pts)
    back = wio.read_point_cloud(path)
    assert back.shape == (200, 3) and back.dtype == np.float64
    if ext == ".pcd":  # PCD stores float32
        np.testing.assert_allclose(back, pts, rtol=1e-6, atol=1e-6)
    else:
        np.testing.assert_array_equal(back, pts)


@pytest.mark.parametrize("ext,ascii_", [(".ply", False), (".ply", True), (".pcd", False), (".pcd", True)])
def test_ply_and_pcd_written_by_open3d_read_back_same_points(tmp_path, rng, ext, ascii_):
    import open3d as o3d

    pts = rng.uniform(-2, 2, size=(100, 3))
    path = tmp_path / f"o3d{ext}"
    assert o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)),
                                    write_ascii=ascii_)
    tol = 1e-5 if ascii_ else 1e-6  # open3d writes float32 binary, 6 significant digits as text
    np.testing.assert_allclose(wio.read_point_cloud(path), pts, rtol=tol, atol=tol)
    np.testing.assert_allclose(wio.load_cloud(str(path)), pts, rtol=tol, atol=tol)


def test_xyz_text_with_extra_columns_comments_and_blank_lines_reads_first_three(tmp_path):
    path = tmp_path / "scan.XYZ"
    path.write_text("# x y z r g b\n1 2 3 255 0 0\n\n  -1.5\t0.25 4e-1  10 10 10\n0 0 1 # trailing comment\n")
    np.testing.assert_array_equal(wio.read_point_cloud(path), [[1, 2, 3], [-1.5, 0.25, 0.4], [0, 0, 1]])


def test_points_from_files_are_not_converted_to_another_frame(tmp_path):
    pts = np.array([[0.0, 2.0, 0.0], [0.1, 2.5, 1.7]])  # world: ahead, and up
    np.testing.assert_array_equal(wio.read_point_cloud(wio.write_point_cloud(tmp_path / "w.ply", pts)), pts)


def test_load_cloud_accepts_array_and_rejects_bad_arrays():
    pts = np.arange(12.0).reshape(4, 3)
    out = wio.load_cloud(pts)
    np.testing.assert_array_equal(out, pts)
    assert out is not pts and out.dtype == np.float64
    np.testing.assert_array_equal(wio.load_cloud([[1, 2, 3]]), [[1.0, 2.0, 3.0]])
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        wio.load_cloud(np.zeros((4, 2)))
    with pytest.raises(InputError, match="no points"):
        wio.load_cloud(np.zeros((0, 3)))
    bad = pts.copy()
    bad[1, 0], bad[3, 2] = np.nan, np.inf
    with pytest.raises(InputError, match="contains 2 non-finite points"):
        wio.load_cloud(bad)


def test_validate_points_names_the_source_and_counts_non_finite_points():
    bad = np.zeros((5, 3))
    bad[0] = np.nan
    bad[2, 1] = -np.inf
    with pytest.raises(InputError, match=r"my cloud: contains 2 non-finite points"):
        wio.validate_points(bad, source="my cloud")
    with pytest.raises(InputError, match="my cloud"):
        wio.validate_points([[1, 2, 3], [4, 5]], source="my cloud")
    with pytest.raises(InputError, match="my cloud"):
        wio.validate_points(np.zeros(3), source="my cloud")
    with pytest.raises(InputError, match="my cloud"):
        wio.validate_points("abc", source="my cloud")


# ---------------------------------------------------------------------------------------------
# bad inputs: InputError naming the file
# ---------------------------------------------------------------------------------------------

_PLY_HEADER = (
    b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
    b"property float x\nproperty float y\nproperty float z\nend_header\n"
)


def _bad_input(kind: str, tmp_path: Path, rng):
    """(path, callable reading it, regex the message must match besides the file name)."""
    if kind == "missing png":
        return tmp_path / "nope.png", wio.read_depth_png, "not found"
    if kind == "missing ply":
        return tmp_path / "nope.ply", wio.read_point_cloud, "not found"
    if kind == "missing via load_cloud":
        return tmp_path / "nope.pcd", wio.load_cloud, "not found"
    if kind == "corrupt png":
        p = tmp_path / "random.png"
        p.write_bytes(rng.integers(0, 256, 2000).astype(np.uint8).tobytes())
        return p, wio.read_depth_png, "not a PNG"
    if kind == "truncated png":
        good = _save_png(tmp_path / "good.png", rng.integers(1, 5000, (60, 80)).astype(np.uint16))
        p = tmp_path / "truncated.png"
        p.write_bytes(good.read_bytes()[:120])
        return p, wio.read_depth_png, "corrupt"
    if kind == "8-bit png":
        return _save_png(tmp_path / "eight.png", rng.integers(1, 255, (6, 8)).astype(np.uint8)), \
            wio.read_depth_png, "8-bit"
    if kind == "rgb png":
        return _save_png(tmp_path / "colour.png", rng.integers(1, 255, (6, 8, 3)).astype(np.uint8)), \
            wio.read_depth_png, "RGB"
    if kind == "all-zero depth":
        return _save_png(tmp_path / "zeros.png", np.zeros((6, 8), np.uint16)), wio.read_depth_png, "no valid pixel"
    if kind == "all-zero depth via load_cloud":
        return _save_png(tmp_path / "zeros2.png", np.zeros((6, 8), np.uint16)), \
            lambda p: wio.load_cloud(p, intrinsics=SMALL), "no valid pixel"
    if kind == "corrupt ply":
        p = tmp_path / "random.ply"
        p.write_bytes(rng.integers(0, 256, 2000).astype(np.uint8).tobytes())
        return p, wio.read_point_cloud, "corrupt PLY"
    if kind == "truncated ply":
        p = tmp_path / "short.ply"
        p.write_bytes(_PLY_HEADER + np.zeros(30, np.float32).tobytes())  # 10 of 100 vertices
        return p, wio.read_point_cloud, "truncated"
    if kind == "empty ply":
        p = tmp_path / "empty.ply"
        p.write_bytes(_PLY_HEADER.replace(b"vertex 100", b"vertex 0"))
        return p, wio.read_point_cloud, "no points"
    if kind == "ply with nan":
        p = tmp_path / "nan.ply"
        data = rng.normal(size=(100, 3)).astype(np.float32)
        data[[3, 50, 99], 1] = np.nan
        p.write_bytes(_PLY_HEADER + data.tobytes())
        return p, wio.read_point_cloud, "contains 3 non-finite points"
    if kind == "corrupt pcd":
        p = tmp_path / "random.pcd"
        p.write_bytes(rng.integers(0, 256, 2000).astype(np.uint8).tobytes())
        return p, wio.read_point_cloud, "PCD"
    if kind == "truncated ascii pcd":
        p = tmp_path / "short.pcd"
        p.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\n"
                     "POINTS 10\nDATA ascii\n1 2 3\n4 5 6\n")
        return p, wio.read_point_cloud, "truncated"
    if kind == "xyz with 2 columns":
        p = tmp_path / "flat.xyz"
        p.write_text("1 2 3\n4 5\n")
        return p, wio.read_point_cloud, "line 2"
    if kind == "xyz not numeric":
        p = tmp_path / "words.xyz"
        p.write_text("1 2 3\na b c\n")
        return p, wio.read_point_cloud, "not numeric"
    if kind == "xyz binary garbage":
        p = tmp_path / "garbage.xyz"
        p.write_bytes(b"\xff\xfe\x00\x81" * 100)
        return p, wio.read_point_cloud, "XYZ"
    if kind == "empty xyz":
        p = tmp_path / "blank.xyz"
        p.write_text("# only a comment\n\n")
        return p, wio.read_point_cloud, "no points"
    if kind == "unknown extension":
        p = tmp_path / "cloud.obj"
        p.write_text("v 1 2 3\n")
        return p, wio.read_point_cloud, "unknown point-cloud extension"
    if kind == "unknown extension via load_cloud":
        p = tmp_path / "depth.jpg"
        p.write_bytes(b"\xff\xd8\xff")
        return p, wio.load_cloud, "unknown input extension"
    raise AssertionError(kind)


BAD_INPUTS = [
    "missing png", "missing ply", "missing via load_cloud", "corrupt png", "truncated png", "8-bit png",
    "rgb png", "all-zero depth", "all-zero depth via load_cloud", "corrupt ply", "truncated ply", "empty ply",
    "ply with nan", "corrupt pcd", "truncated ascii pcd", "xyz with 2 columns", "xyz not numeric",
    "xyz binary garbage", "empty xyz", "unknown extension", "unknown extension via load_cloud",
]


@pytest.mark.parametrize("kind", BAD_INPUTS)
def test_bad_input_raises_input_error_naming_the_file(tmp_path, rng, kind):
    path, reader, pattern = _bad_input(kind, tmp_path, rng)
    with pytest.raises(InputError, match=pattern) as info:
        reader(path)
    assert path.name in str(info.value)


def test_directory_instead_of_file_raises_input_error(tmp_path):
    d = tmp_path / "folder.ply"
    d.mkdir()
    with pytest.raises(InputError, match="folder.ply"):
        wio.read_point_cloud(d)


# ---------------------------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------------------------

WRITERS = [
    ("depth.png", lambda p: wio.write_depth_png(p, np.full((6, 8), 1.25))),
    ("cloud.ply", lambda p: wio.write_point_cloud(p, np.ones((5, 3)))),
    ("cloud.xyz", lambda p: wio.write_point_cloud(p, np.ones((5, 3)))),
    ("cloud.pcd", lambda p: wio.write_point_cloud(p, np.ones((5, 3)))),
    ("cloud.npy", lambda p: wio.write_point_cloud(p, np.ones((5, 3)))),
]


@pytest.mark.parametrize("name,write", WRITERS, ids=[w[0] for w in WRITERS])
def test_write_leaves_no_temporary_file_and_replaces_from_same_folder(tmp_path, monkeypatch, name, write):
    calls = []
    real_replace = os.replace

    def spy(src, dst):
        calls.append((Path(src), Path(dst)))
        assert not Path(dst).exists()  # nothing visible under the final name before the rename
        assert Path(src).stat().st_size > 0
        real_replace(src, dst)

    monkeypatch.setattr(wio.os, "replace", spy)
    target = tmp_path / name
    write(target)
    assert len(calls) == 1
    src, dst = calls[0]
    assert dst == target and src.parent == target.parent and src != target
    assert sorted(os.listdir(tmp_path)) == [name]
    assert target.stat().st_mode & 0o777 == 0o666 & ~process_umask()  # what open() gives a new file


@pytest.mark.parametrize("name,write", WRITERS, ids=[w[0] for w in WRITERS])
def test_failed_write_keeps_old_file_and_leaves_no_temporary(tmp_path, monkeypatch, name, write):
    target = tmp_path / name
    target.write_bytes(b"old content")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(wio.os, "replace", broken_replace)
    with pytest.raises(InputError, match=name):
        write(target)
    assert target.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == [name]


def test_write_point_cloud_rejects_bad_points_unknown_extension_and_missing_folder(tmp_path):
    with pytest.raises(InputError, match="contains 1 non-finite points"):
        wio.write_point_cloud(tmp_path / "a.ply", [[0, 0, np.nan]])
    with pytest.raises(InputError, match="unknown point-cloud extension"):
        wio.write_point_cloud(tmp_path / "a.obj", np.ones((2, 3)))
    with pytest.raises(InputError, match="does not exist"):
        wio.write_point_cloud(tmp_path / "no" / "a.ply", np.ones((2, 3)))
    with pytest.raises(InputError, match=r"\(H, W\)"):
        wio.write_depth_png(tmp_path / "d.png", np.ones(5))
    assert os.listdir(tmp_path) == []


def test_import_warpose_io_and_clean_needs_only_numpy():
    code = (
        "import sys\n"
        "for m in ('open3d', 'PIL', 'PIL.Image'): sys.modules[m] = None\n"
        "import warpose.io, warpose.clean\n"
        "import numpy as np\n"
        "print(warpose.io.validate_points(np.zeros((2, 3))).shape)\n"
    )
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "(2, 3)" in out.stdout
