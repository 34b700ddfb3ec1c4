"""The track video: each frame's depth with its projected skeleton, encoded with PyAV.

A video frame is the depth image at the recording's size (near bright, far dark, no
measurement black) with every link drawn as a line from its joint to its far end in the
colours of :func:`warpose.plot.link_colors` (left blue, right red, centre green) and the
joints as dots, projected with the recording's intrinsics
(:func:`warpose.plot.skeleton_pixels`). H.264 (``libx264``) in an MP4, ``yuv420p`` where the
width and height are even (what every player plays), ``yuv444p`` otherwise, so a video
frame always has the input's size. PyAV is the ``video`` extra (``pip install
'warpose[video]'``): the FFmpeg libraries it brings are about 36 MB.
"""

from __future__ import annotations

import os
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from .errors import InputError
from .extras import require
from .io import file_mode
from .plot import link_colors, skeleton_pixels
from .sequence import check_rate

__all__ = ["depth_frame_image", "write_video", "write_track_video", "read_video_frames"]


def depth_frame_image(depth: np.ndarray, result=None, intrinsics=None, *, near: float | None = None,
                      far: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8: the depth [m] in grey (near bright) with the result's skeleton on it.

    Args:
        depth: (H, W) depth [m], 0 = no measurement.
        result: an :class:`~warpose.api.InferResult` (or None: the depth alone).
        intrinsics: the camera that made the depth (needed with a result).
        near, far: depth range of the grey scale [m] (default the frame's 2nd-98th percentile).
    """
    from PIL import Image, ImageDraw

    d = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    if valid.any():
        lo = float(np.percentile(d[valid], 2)) if near is None else float(near)
        hi = float(np.percentile(d[valid], 98)) if far is None else float(far)
    else:
        lo, hi = 0.0, 1.0
    span = max(hi - lo, 1e-6)
    g = np.zeros(d.shape, dtype=np.float64)
    g[valid] = 1.0 - 0.8 * np.clip((d[valid] - lo) / span, 0.0, 1.0)
    grey = (255.0 * g).astype(np.uint8)
    img = Image.fromarray(np.stack([grey] * 3, axis=-1))
    if result is not None:

        start, end, joints = skeleton_pixels(result, intrinsics)
        colors = (255 * link_colors(result.link_names)[:, :3]).astype(int)
        draw = ImageDraw.Draw(img)
        width = max(1, int(round(min(d.shape) / 160)))
        for k in range(len(start)):
            if float(result.link_length[k]) <= 0 or not (np.all(np.isfinite(start[k])) and np.all(np.isfinite(end[k]))):
                continue
            draw.line([tuple(start[k]), tuple(end[k])], fill=tuple(colors[k]), width=width + 1)
        r = width + 1
        for u, v in joints:
            if np.isfinite(u) and np.isfinite(v):
                draw.ellipse([u - r, v - r, u + r, v + r], fill=(255, 220, 40))
    return np.asarray(img)


def _rate(fps: float) -> Fraction:
    """The video's rate (``MIN_FPS`` to ``MAX_FPS`` of :mod:`warpose.sequence`: FFmpeg's time
    base is a ratio of 32-bit integers)."""
    return Fraction(check_rate(fps, "video")).limit_denominator(1001)


def write_video(path, frames, fps: float = 30.0, *, size: tuple[int, int] | None = None) -> Path:
    """Encode (H, W, 3) uint8 frames as an H.264 MP4, atomically (a temporary file, then renamed).

    Args:
        path: the ``.mp4`` to write.
        frames: an iterable of (H, W, 3) uint8 images, all of one size.
        fps: frames per second.
        size: (W, H) expected (default the first frame's).

    Raises:
        MissingExtraError: PyAV is not installed (the ``video`` extra).
        InputError: no frame, frames of different sizes, or the file cannot be written.
    """

    require("video", "the track video (track.mp4)")
    import av

    target = Path(path)
    rate = _rate(fps)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp.mp4", dir=target.parent)
    os.close(fd)
    n = 0
    try:
        with av.open(tmp, mode="w", format="mp4") as container:
            stream = None
            for img in frames:
                a = np.ascontiguousarray(img, dtype=np.uint8)
                if a.ndim != 3 or a.shape[2] != 3:
                    raise InputError(f"{target}: video frame {n} has shape {a.shape}, expected (H, W, 3)")
                if stream is None:
                    w, h = (a.shape[1], a.shape[0]) if size is None else size
                    stream = container.add_stream("libx264", rate=rate)
                    stream.width, stream.height = w, h
                    stream.pix_fmt = "yuv420p" if w % 2 == 0 and h % 2 == 0 else "yuv444p"
                    stream.options = {"crf": "20", "preset": "veryfast"}
                if (a.shape[1], a.shape[0]) != (stream.width, stream.height):
                    raise InputError(f"{target}: video frame {n} is {a.shape[1]}x{a.shape[0]}, the video "
                                     f"{stream.width}x{stream.height}")
                frame = av.VideoFrame.from_ndarray(a, format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
                n += 1
            if stream is None:
                raise InputError(f"{target}: no frame to write")
            for packet in stream.encode():
                container.mux(packet)
        os.chmod(tmp, file_mode(target))  # mkstemp makes 0600: the target's mode, or the umask's
        os.replace(tmp, target)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, (OSError, av.error.FFmpegError)) and not isinstance(e, InputError):
            raise InputError(f"{target}: cannot write the video ({' '.join(str(e).split())[:200]})") from None
        raise
    return target


def write_track_video(path, recording, results: list, *, fps: float | None = None) -> Path:
    """The track video of ``results`` (one per frame, frame i of ``recording`` under result i)."""
    n = len(results)
    if n == 0:
        raise InputError(f"{path}: no tracked frame to draw")
    intr = recording.intrinsics

    def frames():
        for fr, res in zip(recording.frames(), results):
            yield depth_frame_image(fr.depth, res, intr)

    return write_video(path, frames(), fps=recording.fps if fps is None else fps, size=(intr.width, intr.height))


def read_video_frames(path) -> tuple[int, int, int]:
    """(frames, width, height) of a video, decoded frame by frame (for checks and tests)."""

    require("video", "reading a video")
    import av

    n, w, h = 0, None, None
    with av.open(str(path)) as c:
        for f in c.decode(video=0):
            n += 1
            w, h = f.width, f.height
    return n, w, h
