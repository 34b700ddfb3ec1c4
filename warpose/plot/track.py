"""The track picture of ``warpose track``: fitness and seconds per frame over a recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .draw import new_figure, save_png

__all__ = ["track_plot"]


def track_plot(path, rows, *, title: str | None = None) -> Path:
    """Fitness and seconds per frame over a tracked recording (``warpose track``'s track.png).

    Args:
        path: the PNG to write.
        rows: the track's results as dicts (lines of ``track.jsonl``: ``fitness`` and a
            ``track`` record with ``frame``, ``mode`` and ``seconds``).
        title: optional title.

    Returns:
        The path written. Frames that got a full search (the first, and re-inits after a
        track loss) are marked.
    """
    if not rows:
        raise InputError("track plot: no frame to plot")
    frame = np.array([r["track"]["frame"] for r in rows], dtype=np.int64)
    fit = np.array([r["fitness"] for r in rows], dtype=np.float64)
    sec = np.array([r["track"]["seconds"] for r in rows], dtype=np.float64)
    mode = [r["track"]["mode"] for r in rows]
    fig = new_figure((8.0, 5.0))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(frame, fit, color="tab:blue", lw=1.2, label="fitness (Eq. 1)")
    ref = [r["track"].get("reference") for r in rows]
    rf = np.array([np.nan if x is None else x for x in ref], dtype=np.float64)
    if np.isfinite(rf).any():
        ax1.plot(frame, rf, color="tab:gray", lw=0.8, ls=":", label="loss level (median of the recent good frames)")
    for kind, color, label in (("start", "tab:green", "full search (first frame)"),
                               ("reinit", "tab:red", "track lost: full search again")):
        sel = [i for i, m in enumerate(mode) if m == kind]
        if sel:
            ax1.scatter(frame[sel], fit[sel], color=color, s=18, zorder=3, label=label)
            for i in sel:
                ax2.axvline(frame[i], color=color, lw=0.6, alpha=0.6)
    ax1.set_ylabel("fitness")
    ax1.legend(fontsize=7, loc="lower left")
    ax1.grid(alpha=0.3)
    ax2.plot(frame, sec, color="tab:orange", lw=1.2)
    ax2.set_ylabel("seconds per frame")
    ax2.set_xlabel("frame")
    ax2.set_yscale("log" if sec.max() > 20 * max(np.median(sec), 1e-9) else "linear")
    ax2.grid(alpha=0.3)
    if title:
        ax1.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_png(fig, path)
