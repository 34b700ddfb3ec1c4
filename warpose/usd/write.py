"""Writing a stage to a file atomically: a temporary file beside the target, read back (a
``.usdz`` as a whole zip), flushed to disk, then renamed; nothing is left behind on failure."""

from __future__ import annotations

import os
import re
import tempfile
import zipfile
from pathlib import Path

from ..errors import WarposeError
from ..io import file_mode
from .base import UsdWriteError, pxr_modules

__all__ = ["write_stage", "export_layer"]


def export_layer(layer, path: str) -> bool:
    """``layer.Export(path)``; the one call that writes a USD layer (tests replace it)."""
    return bool(layer.Export(path))


def _check_written(path: str, ext: str, target: Path) -> None:
    """Read back what was written: a ``.usdz`` must be a whole zip holding a USD layer, any other
    file must open as a USD layer. Raises UsdWriteError otherwise (a full disk can leave a
    short file behind a write that reported success)."""
    _, Sdf, _, _, _, _, _ = pxr_modules()
    if ext == ".usdz":
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
                bad = z.testzip()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
            raise UsdWriteError(f"{target}: the usdz package came out broken ({e}); is the disk full?") from None
        if bad is not None or not any(n.lower().endswith((".usdc", ".usda", ".usd")) for n in names):
            raise UsdWriteError(f"{target}: the usdz package came out broken (no whole USD layer inside); is the disk full?")
        return
    try:
        layer = Sdf.Layer.OpenAsAnonymous(path)
    except Exception as e:  # pxr raises Tf.ErrorException
        raise UsdWriteError(f"{target}: the written USD file cannot be read back ({_one_line(e)}); is the disk full?") from None
    if layer is None:
        raise UsdWriteError(f"{target}: the written USD file cannot be read back; is the disk full?")


def _one_line(e) -> str:
    """The reason in an error, on one line: for pxr's ``Tf.ErrorException`` ("Error in 'f' at
    line n in file x : 'reason'") the first quoted reason, else the message cut to 300 characters."""
    text = " ".join(str(e).split())
    m = re.search(r" : '([^']+)'", text)
    return m.group(1) if m else text[:300]


def write_stage(stage, target: Path, ext: str) -> None:
    """Write the stage to ``target`` atomically: a temporary file beside it, read back and
    flushed to disk, then renamed. On any failure the temporary file goes and an existing
    ``target`` is left untouched.

    Raises:
        UsdWriteError: the file cannot be written (the message says why).
    """
    _, Sdf, _, _, _, UsdUtils, _ = pxr_modules()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{ext}", dir=target.parent)
        os.close(fd)
    except OSError as e:
        raise UsdWriteError(f"{target}: cannot write USD ({e.strerror or e})") from None
    try:
        try:
            if ext == ".usdz":
                with tempfile.TemporaryDirectory(prefix="warpose-usdz-") as d:
                    inner = os.path.join(d, f"{target.stem or 'warpose'}.usdc")
                    if not export_layer(stage.GetRootLayer(), inner):
                        raise UsdWriteError(f"{target}: cannot write the USD layer for the usdz package")
                    if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(inner), tmp):
                        raise UsdWriteError(f"{target}: cannot write the usdz package")
            elif not export_layer(stage.GetRootLayer(), tmp):
                raise UsdWriteError(f"{target}: cannot write USD")
        except WarposeError:
            raise
        except Exception as e:  # pxr.Tf.ErrorException (e.g. no space left), OSError
            raise UsdWriteError(f"{target}: cannot write USD ({_one_line(e)})") from None
        _check_written(tmp, ext, target)
        try:
            os.chmod(tmp, file_mode(target))  # mkstemp makes 0600: the target's mode, or the umask's
            with open(tmp, "rb+") as fh:  # on disk before the rename makes it visible
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except OSError as e:
            raise UsdWriteError(f"{target}: cannot write USD ({e.strerror or e})") from None
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
