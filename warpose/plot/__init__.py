"""Pictures of fitted poses, predictor usage and skeletons (PNG, matplotlib with the Agg backend).

Matplotlib (a dependency) is imported at the top of the functions that draw, so ``import
warpose.plot`` stays cheap. The parts: :mod:`.posed` (poses and projection), :mod:`.draw`
(figures, colours, capsules), :mod:`.pictures` (the three pictures). Figures are built on their own Agg canvas, never through
the pyplot figure manager, and every PNG is written atomically: to a temporary file in the
target folder, then renamed over the target, so a reader never sees half a picture.

Conventions (those of :mod:`warpose.camera`): world points are Z-up meters with the camera at
the origin looking along +Y; pixel ``(u, v)`` = (column, row) =
``(fx * x / z + cx, fy * y / z + cy)`` of the camera-frame point ``(x, y, z)``, pixel centres
at integer coordinates (as :func:`warpose.io.depth_to_points` back-projects them).
"""

from __future__ import annotations

from .draw import SIDE_CMAPS, SIDE_WORDS, facing, link_colors, link_sides
from .pictures import predictor_histogram, result_figure, result_picture, skeleton_picture
from .posed import MAX_CLOUD_POINTS, Posed, posed_of, project_points, skeleton_pixels
from .track import track_plot

__all__ = [
    "result_picture",
    "result_figure",
    "link_sides",
    "link_colors",
    "facing",
    "predictor_histogram",
    "skeleton_picture",
    "project_points",
    "skeleton_pixels",
    "posed_of",
    "Posed",
    "MAX_CLOUD_POINTS",
    "SIDE_CMAPS",
    "SIDE_WORDS",
    "track_plot",
]
