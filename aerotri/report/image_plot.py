"""Image-space residual plots of a bundle (PNG; matplotlib imported lazily, Agg).

* :func:`photo_residuals_png`: residual vectors over the frame, one small panel per photo
  (every photo of a block of up to :data:`MAX_PHOTO_PANELS`, else the photos with the
  largest RMS residual, :func:`photos_to_draw`), one exaggeration for all panels, stated
  in the caption and drawn as a key arrow; rejected observations as red crosses with their
  (recomputed) residual in red.
* :func:`residual_field_png`: the format-wide mean residual field of each camera, the
  mean vector of every cell of a grid over the frame across all photos
  (:func:`aerotri.report.imagespace.mean_field`): where lens distortion and film
  deformation show (a radial pattern, a scale difference of x and y).
* :func:`tie_points_png`: the tie-point distribution, the points measured on each photo
  over its frame (one small panel per photo, from the block's observations: any block,
  any method), coloured by their rays, with the 3 x 3 areas of the standard positions
  and how many of them hold a point.
"""

from __future__ import annotations

import math

import numpy as np

from aerotri.report.imagespace import GRUBER_CELLS, ImageResiduals, PhotoPoints, mean_field
from aerotri.report.plot import nice_length, pyplot, to_png

MAX_PHOTO_PANELS = 16
"""Most photos drawn by :func:`photo_residuals_png` (a 4 x 4 page of A4): a block of more
shows the photos with the largest RMS image residual (the mean field shows every photo)."""

MAX_POINT_PANELS = 64
"""Most photos drawn by :func:`tie_points_png` (8 x 8 panels); a block of more shows the
photos whose points cover the fewest areas (then the fewest points), weakest first."""
RAY_CLASSES = ((2, 2, "2 rays", "0.55"), (3, 3, "3", "tab:blue"), (4, 6, "4-6", "tab:green"),
               (7, None, "7+", "tab:purple"))
"""Colours of :func:`tie_points_png` by the point's rays (low, high or None, label,
colour); a point of one ray (not tied) is drawn hollow."""

FIELD_BINS = 9
"""Cells along each side of the frame of :func:`residual_field_png`."""


def photos_to_draw(res: ImageResiduals, max_panels: int = MAX_PHOTO_PANELS) -> np.ndarray:
    """Indices into ``res.photo_ids`` of the photos of :func:`photo_residuals_png`: all (in
    block order) when there are at most ``max_panels``, else the ``max_panels`` with the
    largest RMS residual (ties: the most rejected observations), worst first."""
    n = len(res.photo_ids)
    if n <= max_panels:
        return np.arange(n)
    rms = np.nan_to_num(res.photo_rms_um(), nan=-1.0)
    n_rej = np.bincount(res.photo[res.rejected], minlength=n)
    return np.lexsort((-n_rej, -rms))[:max_panels]


def exaggeration(lengths_mm, frame_mm: float, share: float) -> float:
    """A round factor (1, 2, 5 x 10^k) that draws the 95th percentile of ``lengths_mm`` at
    about ``share`` of ``frame_mm``."""
    a = np.asarray(lengths_mm, float)
    a = a[np.isfinite(a) & (a > 0)]
    if not a.size:
        return 1.0
    target = share * frame_mm / float(np.percentile(a, 95))
    return nice_length(target, down=True)


def _frame(ax, fmt):
    w, h = fmt
    ax.plot([-w / 2, w / 2, w / 2, -w / 2, -w / 2], [-h / 2, -h / 2, h / 2, h / 2, -h / 2],
            color="0.6", lw=0.6)
    ax.set_xlim(-0.55 * w, 0.55 * w)
    ax.set_ylim(-0.55 * h, 0.55 * h)
    ax.set_aspect("equal")


def significant_cells(mean_mm, count, v_mm, chi2_99: float = 9.21) -> np.ndarray:
    """Cells whose mean vector differs from zero at 99 %: ``|mean|^2 n / s^2 > chi2``
    (2 degrees of freedom), s the RMS residual component of all the camera's
    observations (the standard error of a cell's mean is s / sqrt(n))."""
    v = np.asarray(v_mm, float).reshape(-1, 2)
    v = v[np.all(np.isfinite(v), axis=1)]
    s2 = float(np.mean(v * v)) if len(v) else float("nan")
    m = np.asarray(mean_mm, float).reshape(-1, 2)
    if not (np.isfinite(s2) and s2 > 0):
        return np.zeros(len(m), bool)
    return np.sum(m * m, axis=1) * np.asarray(count, float) / s2 > chi2_99


def photo_residuals_png(res: ImageResiduals, photos=None, *, title: str = "") -> bytes:
    """Residual vectors over the frame of ``photos`` (indices into ``res.photo_ids``;
    default :func:`photos_to_draw`) as PNG bytes."""
    plt = pyplot()
    photos = photos_to_draw(res) if photos is None else np.asarray(photos, int)
    ok = ~res.rejected & np.all(np.isfinite(res.v_mm), axis=1)
    frame = max(max(f) for f in res.format_mm.values()) if res.format_mm else 180.0
    scale = exaggeration(np.hypot(*res.v_mm[ok].T), frame, 0.09)
    fig, axes = _frame_panels(plt, len(photos), 0.9)
    rms = res.photo_rms_um()
    key_um = nice_length(1000.0 * 0.09 * frame / scale)
    for ax, i in zip(axes.flat, photos):
        rows = res.photo == i
        cam = res.camera[int(np.flatnonzero(rows)[0])] if rows.any() else ""
        _frame(ax, res.format_mm.get(cam, (180.0, 180.0)))
        k, rj = rows & ok, rows & res.rejected
        q = ax.quiver(*res.xy_mm[k].T, *(scale * res.v_mm[k]).T, angles="xy",
                      scale_units="xy", scale=1.0, width=0.006, color="tab:blue")
        if rj.any():
            ax.plot(*res.xy_mm[rj].T, "x", color="tab:red", ms=5, mew=1.2)
            good = rj & np.all(np.isfinite(res.v_mm), axis=1)
            ax.quiver(*res.xy_mm[good].T, *(scale * res.v_mm[good]).T, angles="xy",
                      scale_units="xy", scale=1.0, width=0.006, color="tab:red")
        ax.set_title(f"{res.photo_ids[i]}: {int(k.sum())} obs, RMS {rms[i]:.1f} um"
                     + (f", {int(rj.sum())} rej." if rj.any() else ""), fontsize=6.5)
        # no ticks: the frame outline and the caption give the scale (tick labels on 16
        # panels cost seconds of layout)
        ax.set_xticks([])
        ax.set_yticks([])
        if ax is axes.flat[0]:
            ax.quiverkey(q, 0.3, 1.17, scale * key_um / 1000.0, f"{key_um:g} um",
                         labelpos="E", coordinates="axes", fontproperties={"size": 6})
    which = _which(len(photos), len(res.photo_ids), "with the largest RMS residual, worst first")
    caption = (f"image residuals (measured - computed) over the frame ({frame:g} mm), "
               f"{which};\narrows x{scale:g}; red: rejected observations (x) and their "
               "residual")
    return _frames_png(fig, title, caption)


def residual_field_png(res: ImageResiduals, *, bins: int = FIELD_BINS,
                       title: str = "") -> bytes:
    """The mean residual field of each camera (kept observations of all its photos) as
    PNG bytes: one panel per camera, the mean vector of each of ``bins`` x ``bins`` cells
    (3 observations or more), its exaggeration and a key arrow."""
    plt = pyplot()
    cams = sorted(set(res.camera))
    ok = ~res.rejected & np.all(np.isfinite(res.v_mm), axis=1)
    cam = np.array(res.camera, object)
    ncol = min(2, len(cams)) or 1
    nrow = max(1, math.ceil(len(cams) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 4.6 * nrow + 0.5), dpi=110,
                             squeeze=False)
    for ax, c in zip(axes.flat, cams):
        fmt = res.format_mm.get(c, (180.0, 180.0))
        sel = ok & (cam == c)
        centres, mean, count = mean_field(res.xy_mm[sel], res.v_mm[sel], fmt, bins)
        sig = significant_cells(mean, count, res.v_mm[sel])
        _frame(ax, fmt)
        scale = exaggeration(np.hypot(*mean.T) if len(mean) else [], max(fmt), 0.45 / bins)
        key_um = nice_length(1000.0 * 0.45 / bins * max(fmt) / scale)
        for part, colour in ((~sig, "0.65"), (sig, "tab:purple")):
            q = ax.quiver(*centres[part].T, *(scale * mean[part]).T, angles="xy",
                          scale_units="xy", scale=1.0, width=0.005, color=colour,
                          pivot="middle")
        ax.quiverkey(q, 0.25, 1.03, scale * key_um / 1000.0, f"{key_um:g} um", labelpos="E",
                     coordinates="axes", fontproperties={"size": 7})
        mean_len = (1000.0 * float(np.sqrt(np.mean(np.sum(mean ** 2, axis=1))))
                    if len(mean) else float("nan"))
        n_ph = len(set(res.photo[sel].tolist()))
        ax.set_title(f"camera '{c}': {int(sel.sum())} observations on {n_ph} photos\n"
                     f"{bins} x {bins} cells, arrows x{scale:g}, RMS of the cell means "
                     f"{mean_len:.2f} um; {int(sig.sum())} of {len(sig)} cells significant",
                     fontsize=8, pad=16)
        ax.set_xlabel("x (mm)", fontsize=8)
        ax.set_ylabel("y (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(cams):]:
        ax.axis("off")
    caption = ("mean image residual (measured - computed) per cell of the format, all photos "
               "(purple: the mean differs from zero at 99 %, grey: not);\na systematic pattern "
               "is lens distortion or film deformation left unmodelled")
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return to_png(fig)


def points_to_draw(pp: PhotoPoints, max_panels: int = MAX_POINT_PANELS) -> np.ndarray:
    """Indices into ``pp.photo_ids`` of the photos of :func:`tie_points_png`: all (in block
    order) up to ``max_panels``, else the ``max_panels`` whose points cover the fewest
    areas, then the fewest points, weakest first."""
    n = len(pp.photo_ids)
    if n <= max_panels:
        return np.arange(n)
    return np.lexsort((pp.points_per_photo(), pp.areas_covered()))[:max_panels]


def tie_points_png(pp: PhotoPoints, photos=None, *, title: str = "") -> bytes:
    """The points measured on ``photos`` (indices into ``pp.photo_ids``; default
    :func:`points_to_draw`) over their frames as PNG bytes: one panel per photo, the
    points by their rays (:data:`RAY_CLASSES`), control and check points as triangles,
    rejected observations as red crosses, the 3 x 3 areas of the standard positions
    dashed; the panel title gives the points kept and the areas holding one."""
    plt = pyplot()
    photos = points_to_draw(pp) if photos is None else np.asarray(photos, int)
    fig, axes = _frame_panels(plt, len(photos), 1.0)
    n_kept, areas = pp.points_per_photo(), pp.areas_covered()
    ok = ~pp.rejected
    ground = ok & (pp.role != "tie")
    # dots as large as a photo's points leave room for: 9 film points, hundreds measured
    ms = float(np.clip(14.0 / math.sqrt(max(float(np.median(n_kept[photos])), 1.0)), 1.2, 4.5))
    for ax, i in zip(axes.flat, photos):
        rows = pp.photo == i
        fmt = pp.format_mm.get(pp.photo_camera[i], (180.0, 180.0))
        _frame(ax, fmt)
        for k in range(1, GRUBER_CELLS):        # the areas of the standard positions
            ax.axvline((k / GRUBER_CELLS - 0.5) * fmt[0], color="0.8", lw=0.5, ls="--")
            ax.axhline((k / GRUBER_CELLS - 0.5) * fmt[1], color="0.8", lw=0.5, ls="--")
        tie = rows & ok & ~ground
        single = tie & (pp.rays < 2)
        if single.any():
            ax.plot(*pp.xy_mm[single].T, "o", ms=0.8 * ms, mfc="none", mec="0.4", mew=0.5)
        for low, high, _, colour in RAY_CLASSES:
            sel = tie & (pp.rays >= low) & (pp.rays <= (high if high else np.inf))
            if sel.any():
                ax.plot(*pp.xy_mm[sel].T, "o", ms=ms, color=colour, mew=0)
        g = rows & ground
        if g.any():
            ax.plot(*pp.xy_mm[g].T, "^", ms=max(4.0, 1.3 * ms), mfc="gold", mec="k", mew=0.5)
        rj = rows & pp.rejected
        if rj.any():
            ax.plot(*pp.xy_mm[rj].T, "x", color="tab:red", ms=max(3.5, 1.2 * ms), mew=0.9)
        ax.set_title(f"{pp.photo_ids[i]}: {int(n_kept[i])} pts, "
                     f"{int(areas[i])}/{GRUBER_CELLS ** 2} areas", fontsize=6.5)
        ax.set_xticks([])
        ax.set_yticks([])
        for side in ax.spines.values():   # the frame outline is the border
            side.set_visible(False)
    handles = [plt.Line2D([], [], ls="", marker=".", ms=7, color=c, label=lab)
               for _, _, lab, c in RAY_CLASSES]
    handles += [plt.Line2D([], [], ls="", marker="^", ms=5, mfc="gold", mec="k",
                           label="control / check"),
                plt.Line2D([], [], ls="", marker="x", ms=5, color="tab:red", label="rejected")]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 1.0 - 0.62 / fig.get_figheight()))
    which = _which(len(photos), len(pp.photo_ids), "whose points cover the fewest areas")
    caption = (f"points measured on each photo over its frame (x along the flight), {which}; "
               f"colour: rays of the point;\nareas: the {GRUBER_CELLS} x {GRUBER_CELLS} "
               "fields of the standard positions (dashed) holding a point of two rays or more")
    return _frames_png(fig, title, caption)


def _frame_panels(plt, n: int, head_in: float):
    """A figure of one panel a photo for ``n`` photos, ``head_in`` inches above them for
    the title and caption: 4 panels a row (larger when there are a few), 8 smaller ones
    past 16; the spare panels hidden.  Returns (fig, axes)."""
    ncol = min(8 if n > 16 else 4, max(1, n))
    nrow = max(1, math.ceil(n / ncol))
    size = 1.7 if n > 16 else (2.0 if n > 4 else min(3.4, 7.0 / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(size * ncol, (size + 0.05) * nrow + head_in),
                             dpi=110, squeeze=False)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return fig, axes


def _which(shown: int, n: int, criterion: str) -> str:
    """Which photos a figure of frames shows, for its caption."""
    return "every photo" if shown == n else f"the {shown} of {n} photos {criterion}"


def _frames_png(fig, title: str, caption: str) -> bytes:
    """A figure of one frame per photo, its title and caption above, as PNG bytes."""
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=8)
    top = 1.0 - 1.0 / fig.get_figheight()
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=top, wspace=0.08,
                        hspace=0.35)
    return to_png(fig, tight=False)
