"""The pictures: a fitted pose over its cloud and depth image (:func:`result_picture`), where the
predictors drew their points (:func:`predictor_histogram`, Fig. 8), a skeleton at rest
(:func:`skeleton_picture`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import load_intrinsics
from ..errors import InputError
from ..skeleton import load_skeleton
from .draw import draw_capsules, equal_3d, facing, link_colors, new_figure, save_png, side_legend, tips_of
from .posed import as_points, posed_of, project_points, rasterize, subsample

__all__ = ["result_figure", "result_picture", "predictor_histogram", "skeleton_picture"]


# --------------------------------------------------------------------------- result picture


def result_figure(result_or_pose, points, *, depth=None, intrinsics=None, title=None, color=None):
    """Build (not save) the figure of :func:`result_picture`."""
    import matplotlib
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection

    posed = posed_of(result_or_pose)
    pts = as_points(points)
    intr = load_intrinsics("kinect" if intrinsics is None else intrinsics)
    colors = link_colors(posed.link_names)
    tips = tips_of(posed)

    fig = new_figure((19.5, 7.4))

    # (1) depth image (or the projected cloud) with the skeleton overlaid
    ax = fig.add_axes((0.035, 0.13, 0.29, 0.74))
    if depth is not None:
        try:
            img = np.array(depth, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("depth: not an array of numbers") from None
        if img.ndim != 2:
            raise InputError(f"depth: must be an (H, W) image, got shape {img.shape}")
        if img.shape != (intr.height, intr.width):
            raise InputError(
                f"depth image is {img.shape[1]}x{img.shape[0]} (WxH) but the intrinsics are for "
                f"{intr.width}x{intr.height}; pass the camera's intrinsics"
            )
        img[~np.isfinite(img) | (img <= 0)] = np.nan
        panel = "depth image + fitted skeleton"
    else:
        img = rasterize(pts, intr)
        panel = "cloud projected into the camera + fitted skeleton"
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="#1b1f2a")
    valid = img[np.isfinite(img)]
    vmin, vmax = (np.percentile(valid, [1, 99]) if valid.size else (0.0, 1.0))
    if vmax <= vmin:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    vmin, vmax = vmin - 0.15 * (vmax - vmin + 0.1), vmax + 0.1 * (vmax - vmin)
    if color is not None:  # the colour image under the skeleton instead of the depth
        rgb = np.asarray(color)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or rgb.shape[:2] != (intr.height, intr.width):
            raise InputError(f"colour image: must be {intr.width}x{intr.height} RGB like the depth, got shape {rgb.shape}")
        ax.imshow(rgb, interpolation="nearest")
        panel = panel.replace("depth image", "colour image")
    else:
        im = ax.imshow(np.ma.masked_invalid(img), cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
        from mpl_toolkits.axes_grid1 import make_axes_locatable

        cb = fig.colorbar(im, cax=make_axes_locatable(ax).append_axes("right", size="3%", pad=0.06))
        cb.set_label("depth [m]")

    start = project_points(posed.origin, intr)[0]
    end = project_points(posed.end, intr)[0]
    jpx = project_points(posed.joints, intr)[0]
    ok = np.isfinite(start).all(1) & np.isfinite(end).all(1) & (np.linalg.norm(posed.end - posed.origin, axis=1) > 1e-9)
    segs = np.stack([start, end], axis=1)[ok]
    lc = LineCollection(segs, colors=colors[ok], linewidths=3.0, zorder=3, capstyle="round")
    lc.set_path_effects([patheffects.Stroke(linewidth=5.0, foreground="black"), patheffects.Normal()])
    ax.add_collection(lc)
    jok = np.isfinite(jpx).all(1)
    ax.scatter(jpx[jok, 0], jpx[jok, 1], s=22, c="white", edgecolors="black", linewidths=0.8, zorder=4)
    for k in tips:  # name the far end of every limb (hand_l, shin_r ...): which side is which
        uv = end[k]
        if np.isfinite(uv).all() and -0.5 <= uv[0] <= intr.width - 0.5 and -0.5 <= uv[1] <= intr.height - 0.5:
            t = ax.annotate(posed.link_names[k], xy=(uv[0], uv[1]), xytext=(6, -6), textcoords="offset points",
                            fontsize=8, color=colors[k], fontweight="bold", zorder=5, annotation_clip=True)
            t.set_path_effects([patheffects.Stroke(linewidth=2.5, foreground="black"), patheffects.Normal()])
    ax.set_xlim(-0.5, intr.width - 0.5)
    ax.set_ylim(intr.height - 0.5, -0.5)
    ax.set_aspect("equal")
    face = facing(posed)
    if face is not None:
        panel += ("\nthe fit faces the camera: its left (blue) on the image's right" if face == "front" else
                  "\nthe fit has its back to the camera: its left (blue) on the image's left")
    ax.set_title(panel, fontsize=10)
    ax.set_xlabel("u [pixel]")
    ax.set_ylabel("v [pixel]")

    # (2), (3) two 3D views of the cloud with the capsules
    cloud = subsample(pts)
    views = (("front (from the camera)", 8.0, -90.0, "y"), ("side (from +X)", 8.0, 0.0, "x"))
    size = float(np.clip(4000.0 / max(len(cloud), 1), 0.4, 6.0))
    for i, (name, elev, azim, edge_on) in enumerate(views):
        a3 = fig.add_axes((0.345 + 0.33 * i, 0.08, 0.32, 0.76), projection="3d", computed_zorder=False)
        if len(cloud):  # the cloud first, the capsules (partly transparent) over it
            a3.scatter(cloud[:, 0], cloud[:, 1], cloud[:, 2], s=size, c="#1d3f8f", alpha=0.45, depthshade=False,
                       linewidths=0, zorder=1)
        draw_capsules(a3, posed, colors, elev=elev, azim=azim, alpha=0.8, zorder=2)
        for k in tips:
            a3.text(*posed.end[k], f" {posed.link_names[k]}", fontsize=7, color=colors[k] * np.array([0.8, 0.8, 0.8, 1.0]),
                    fontweight="bold", zorder=6)
        equal_3d(a3, cloud, posed.origin, posed.end, posed.end + posed.radius[:, None], posed.origin - posed.radius[:, None])
        a3.view_init(elev=elev, azim=azim)
        a3.set_title(f"{name}: {len(cloud):,} of {len(pts):,} points", fontsize=10)
        for axis in "xyz":
            if axis == edge_on:  # the axis pointing at the viewer: its ticks would pile up
                getattr(a3, f"set_{axis}ticklabels")([])
            else:
                getattr(a3, f"set_{axis}label")(f"{axis.upper()} [m]")
        a3.tick_params(labelsize=7)

    side_legend(fig, posed, colors, note=" (a fit with left and right swapped explains the cloud as well: "
                 "check which side each colour is on)")
    head = f"{title}\n" if title else ""
    fig.suptitle(head + posed.info, fontsize=12, y=0.985)
    return fig


def result_picture(path, result_or_pose, points, *, depth=None, intrinsics=None, title=None, color=None) -> Path:
    """One PNG of a fitted pose: the skeleton over the depth image, and two 3D views.

    Panel 1 is the depth image (or, without one, the cloud projected into the camera and
    z-buffered) with the skeleton projected onto it: links as coloured segments from their
    start to their far end, joints as white dots. Panels 2 and 3 are a front view (from the
    camera) and a side view (from +X) of the cloud (a fixed random subset of at most
    :data:`MAX_CLOUD_POINTS` points) with the capsules drawn as shaded surfaces, one colour per
    link (the legend names them). The title gives skeleton, variant, fitness and evaluations.

    So that a fit with left and right swapped (which explains the cloud as well as the true one)
    can be seen for what it is, links are coloured by side (:func:`link_colors`: left blue,
    right red, centre green), the far end of every limb is labelled with its link's name in the
    image and the front view, and the image panel says whether the fit faces the camera or has
    its back to it (:func:`facing`).

    Args:
        path: the PNG to write (its folder is created).
        result_or_pose: an :class:`~warpose.api.InferResult`, a ``(skeleton, genome)`` pair
            (skeleton: a :class:`~warpose.skeleton.Skeleton`, preset name or file; genome (G,)),
            or a one-individual :class:`~warpose.skeleton.Pose`.
        points: (N, 3) world cloud [m] (Z up); non-finite rows are skipped; may be empty.
        depth: optional (H, W) depth image [m] (0 or NaN invalid) matching the intrinsics.
        color: optional (H, W, 3) colour image registered to the depth, drawn under the skeleton.
        intrinsics: camera intrinsics (anything :func:`~warpose.camera.load_intrinsics`
            accepts); default the ``kinect`` preset.
        title: optional first title line, above the statistics.

    Returns:
        The path written.

    Raises:
        InputError: malformed points, depth, result or genome, or a depth image whose size is
            not the intrinsics'.
    """
    fig = result_figure(result_or_pose, points, depth=depth, intrinsics=intrinsics, title=title, color=color)
    return save_png(fig, path)


# --------------------------------------------------------------------------- predictor histogram


def predictor_histogram(path, points, usage, *, depth_shape=None, pixels=None, intrinsics=None) -> Path:
    """How often each point was selected in the predictor (Fig. 8 of the paper), as a PNG.

    The cloud's silhouette is drawn in grey on a dark background; every point that was used is
    drawn on top with a colour intensity proportional to its count (the ``hot`` colour map,
    linear from 0 to the largest count; the most used points drawn last).

    With ``pixels`` (the ``(rows, cols)`` that :func:`warpose.io.depth_to_points` returns with
    ``return_pixels=True``) points sit on their own pixels of an image of ``depth_shape`` (default
    the intrinsics' size when given, else just large enough); without, they are projected
    through ``intrinsics`` (default ``kinect``).

    Args:
        path: the PNG to write.
        points: (N, 3) world cloud [m].
        usage: (N,) non-negative counts (e.g. ``InferResult._predictor_usage``).
        depth_shape: optional (H, W) of the image the pixels index.
        pixels: optional ``(rows, cols)``, two (N,) integer arrays.
        intrinsics: camera intrinsics for the projection (and the default image size).

    Returns:
        The path written.

    Raises:
        InputError: shapes that disagree, negative or non-finite counts, pixels outside
            ``depth_shape``.
    """
    import matplotlib
    from matplotlib.colors import ListedColormap, Normalize

    try:
        p = np.asarray(points, dtype=np.float64)
        cnt = np.asarray(usage, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError("predictor_histogram: points and usage must be numeric arrays") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"predictor_histogram: points must have shape (N, 3), got {p.shape}")
    if len(cnt) != len(p):
        raise InputError(f"predictor_histogram: {len(cnt)} usage counts for {len(p)} points")
    if not np.all(np.isfinite(cnt)) or (cnt < 0).any():
        raise InputError("predictor_histogram: usage counts must be finite and >= 0")

    if pixels is not None:
        try:
            rows, cols = (np.asarray(a).reshape(-1) for a in pixels)
        except (TypeError, ValueError):
            raise InputError("predictor_histogram: pixels must be a (rows, cols) pair of arrays") from None
        if len(rows) != len(p) or len(cols) != len(p):
            raise InputError(f"predictor_histogram: pixels give {len(rows)} rows and {len(cols)} cols for {len(p)} points")
        rows = rows.astype(np.int64)
        cols = cols.astype(np.int64)
        if depth_shape is not None:
            H, W = (int(x) for x in tuple(depth_shape)[:2])
        elif intrinsics is not None:
            intr = load_intrinsics(intrinsics)
            H, W = intr.height, intr.width
        else:
            H = int(rows.max()) + 1 if len(rows) else 1
            W = int(cols.max()) + 1 if len(cols) else 1
        if len(rows) and (rows.min() < 0 or cols.min() < 0 or rows.max() >= H or cols.max() >= W):
            raise InputError(f"predictor_histogram: pixels fall outside the {W}x{H} (WxH) image")
        sil = np.zeros((H, W), dtype=bool)
        sil[rows, cols] = True
        u, v = cols.astype(np.float64), rows.astype(np.float64)
        mode = "points on their depth pixels"
    else:
        intr = load_intrinsics("kinect" if intrinsics is None else intrinsics)
        H, W = intr.height, intr.width
        sil = np.isfinite(rasterize(as_points(p), intr))
        uv, _ = project_points(p, intr)
        u, v = uv[:, 0], uv[:, 1]
        mode = "points projected through the intrinsics"

    fig = new_figure((10.0, 8.0))
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(sil.astype(float), cmap=ListedColormap(["#0b0b12", "#4a4d57"]), vmin=0, vmax=1, interpolation="nearest")
    used = (cnt > 0) & np.isfinite(u) & np.isfinite(v)
    top = float(cnt.max()) if cnt.size else 0.0
    norm = Normalize(vmin=0.0, vmax=max(top, 1.0))
    cmap = matplotlib.colormaps["hot"]
    if used.any():
        idx = np.nonzero(used)[0]
        idx = idx[np.argsort(cnt[idx], kind="stable")]  # most used on top
        s = 14.0 if len(idx) < 2000 else (5.0 if len(idx) < 20000 else 1.5)
        sc = ax.scatter(u[idx], v[idx], c=cnt[idx], cmap=cmap, norm=norm, s=s, linewidths=0, marker="s")
    else:
        import matplotlib.cm as cm

        sc = cm.ScalarMappable(norm=norm, cmap=cmap)
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    cb = fig.colorbar(sc, cax=make_axes_locatable(ax).append_axes("right", size="3%", pad=0.08))
    cb.set_label("times selected in the predictor")
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u [pixel]")
    ax.set_ylabel("v [pixel]")
    ax.set_title(
        f"predictor usage ({mode})\n{int(used.sum()):,} of {len(p):,} points selected, "
        f"most often {top:g} times, {cnt.sum():g} selections in all",
        fontsize=11,
    )
    return save_png(fig, path)


# --------------------------------------------------------------------------- skeleton picture


def skeleton_picture(path, skel, genome=None) -> Path:
    """A skeleton's pose in 3D with its link names (for ``warpose skeleton --draw``).

    Args:
        path: the PNG to write.
        skel: a :class:`~warpose.skeleton.Skeleton`, a preset name or a skeleton file.
        genome: optional (G,) genome; default :meth:`~warpose.skeleton.Skeleton.neutral_genome` (the rest pose)
            (root at the origin, joint angles at zero, lengths and radii mid-range).

    Returns:
        The path written.

    Raises:
        SkeletonError: an unknown or invalid skeleton.
        InputError: a genome of the wrong size.
    """
    sk = load_skeleton(skel)
    g = sk.neutral_genome() if genome is None else genome
    posed = posed_of((sk, g))
    L = len(posed.origin)
    colors = link_colors(posed.link_names)
    elev, azim = 18.0, -62.0

    fig = new_figure((10.0, 10.0))
    fig.subplots_adjust(left=0.0, right=1.0, top=0.92, bottom=0.08)
    ax = fig.add_subplot(1, 1, 1, projection="3d", computed_zorder=False)
    draw_capsules(ax, posed, colors, elev=elev, azim=azim, alpha=0.45, zorder=1)
    for k in range(L):
        seg = np.stack([posed.origin[k], posed.end[k]])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="black", lw=1.2, zorder=3)
    j = posed.joints
    ax.scatter(j[:, 0], j[:, 1], j[:, 2], s=18, c="black", depthshade=False, zorder=4)
    ax.text(*j[0], f" {sk.root}", fontsize=8, color="0.2", zorder=5)
    span = float(np.ptp(np.concatenate([posed.origin, posed.end]), axis=0).max()) + 1e-3
    for k, name in enumerate(posed.link_names):
        mid = 0.5 * (posed.origin[k] + posed.end[k])
        # offset each label sideways from the link so labels of nearby links separate
        off = np.array([0.0, 0.0, 0.02 * span]) + 0.03 * span * np.sign(mid[0]) * np.array([1.0, 0.0, 0.0])
        ax.text(*(mid + off), name, fontsize=8, color=colors[k] * np.array([0.6, 0.6, 0.6, 1.0]),
                fontweight="bold", zorder=6)
    equal_3d(ax, posed.origin, posed.end, posed.end + posed.radius[:, None], posed.origin - posed.radius[:, None])
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")
    side_legend(fig, posed, colors, ncol_max=6)
    what = "rest pose (joint angles zero, lengths and radii mid-range)" if genome is None else "given pose"
    fig.suptitle(f"skeleton {sk.name!r}: {sk.n_links} links, {sk.dof_count} degrees of freedom, {what}", fontsize=12)
    return save_png(fig, path)
