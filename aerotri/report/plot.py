"""PNG plots of a block report: check-point residual vectors over the photo footprints and
the control, the control-point residual arrows, the histogram of normalised residuals, the
RMS image residuals per photo (the image-space plots: :mod:`aerotri.report.image_plot`).

matplotlib is imported lazily with the Agg backend (no display needed); each figure is
rendered to memory (``*_png`` functions return the PNG bytes, for the inline images of
report.html; :mod:`aerotri.pipeline.report` writes them atomically).
"""

from __future__ import annotations

import io
import math

import numpy as np


def pyplot():
    """matplotlib.pyplot with the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def to_png(fig, tight: bool = True) -> bytes:
    """The PNG bytes of a figure (closed after); ``tight``: cropped to what is drawn (a
    figure of many panels lays itself out: the crop measures every tick label, seconds)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight" if tight else None)
    pyplot().close(fig)
    return buf.getvalue()


def nice_length(x: float, down: bool = False) -> float:
    """The nearest of 1, 2, 5 x 10^k to ``x`` > 0 (the largest not above ``x`` with
    ``down``): a key arrow's length, an exaggeration factor."""
    if not (np.isfinite(x) and x > 0):
        return 1.0
    e = 10.0 ** math.floor(math.log10(x))
    steps = np.array([1.0, 2.0, 5.0, 10.0]) * e
    if down:
        return float(steps[steps <= x * (1 + 1e-12)].max())
    return float(steps[np.argmin(np.abs(np.log(steps / x)))])


def residuals_png(*, footprints_xy, check_XY, check_dXYZ, control_XY=(), control_roles=(),
                  rejected_XY=(), n_rejected: int | None = None, title: str = "",
                  arrow_scale: float | None = None) -> bytes:
    """The residual plot as PNG bytes.

    Parameters
    ----------
    footprints_xy : ndarray, shape (n, 4, 2)
        Photo outlines on the ground, metres.
    check_XY : ndarray, shape (k, 2)
        Known check-point positions, metres.
    check_dXYZ : ndarray, shape (k, 3)
        Adjusted minus known, metres: arrows dX, dY; colour dZ.
    control_XY : ndarray, shape (c, 2)
    control_roles : sequence of str, shape (c,)
        ``control`` (triangle), ``horizontal`` (square), ``vertical`` (circle).
    rejected_XY : ndarray, shape (r, 2)
        Ground positions of the points of rejected observations (red crosses).
    n_rejected : int, optional
        Rejected observations in all (the legend says how many are drawn when a point
        without a position, one removed whole, is left out).
    title : str
    arrow_scale : float, optional
        Ground metres drawn per metre of residual (default: the longest arrow is 12 % of
        the block width).  The arrows start at the known position.
    """
    plt = pyplot()
    from matplotlib.collections import PolyCollection

    fp = np.asarray(footprints_xy, float).reshape(-1, 4, 2)
    cXY = np.asarray(check_XY, float).reshape(-1, 2)
    d = np.asarray(check_dXYZ, float).reshape(-1, 3)
    gXY = np.asarray(control_XY, float).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(9, 7), dpi=110)
    ax.add_collection(PolyCollection(fp, facecolors="none", edgecolors="0.75", linewidths=0.6))
    if len(fp):
        # a collection does not enter the data limits by itself: the outlines would be cut
        ax.update_datalim(fp.reshape(-1, 2))
    allxy = np.vstack([fp.reshape(-1, 2), cXY, gXY]) if len(fp) else np.vstack([cXY, gXY])
    width = float(np.ptp(allxy[:, 0])) if len(allxy) else 1.0
    ok = np.all(np.isfinite(d[:, :2]), axis=1)
    lengths = np.hypot(d[ok, 0], d[ok, 1])
    if arrow_scale is None:
        arrow_scale = 0.12 * width / lengths.max() if lengths.size and lengths.max() > 0 else 1.0
    if ok.any():
        dz = np.where(np.isfinite(d[ok, 2]), d[ok, 2], 0.0)
        lim = float(np.max(np.abs(dz))) or 1.0
        q = ax.quiver(cXY[ok, 0], cXY[ok, 1], d[ok, 0] * arrow_scale, d[ok, 1] * arrow_scale,
                      100 * dz, cmap="coolwarm", clim=(-100 * lim, 100 * lim), angles="xy",
                      scale_units="xy", scale=1.0, width=0.003)
        fig.colorbar(q, ax=ax, label="dZ (cm)")
        ref = float(np.percentile(lengths, 90)) if lengths.size else 0.0
        if ref > 0:
            # the key sits inside the axes (upper left): outside, bbox_inches="tight" does
            # not see its label and clips it
            # the key arrow is centred on its position: keep its tail inside the axes
            half = 0.5 * ref * arrow_scale / (1.1 * width) if width > 0 else 0.05
            ax.quiverkey(q, min(0.5, 0.03 + half), 0.96, ref * arrow_scale,
                         f"{100 * ref:.1f} cm (plan)",
                         labelpos="E", coordinates="axes", fontproperties={"size": 8})
    if len(cXY):
        ax.plot(cXY[:, 0], cXY[:, 1], ".", color="k", ms=2, label="check point")
    markers = {"control": ("^", "full control"), "horizontal": ("s", "horizontal control"),
               "vertical": ("o", "vertical control")}
    roles = np.array(list(control_roles), dtype=object)
    for role, (mk, label) in markers.items():
        sel = roles == role if len(roles) else np.zeros(0, bool)
        if np.any(sel):
            ax.plot(gXY[sel, 0], gXY[sel, 1], mk, mfc="none", mec="tab:green", ms=7, label=label)
    rXY = np.asarray(rejected_XY, float).reshape(-1, 2)
    if len(rXY):
        n_all = len(rXY) if n_rejected is None else n_rejected
        count = f"{len(rXY)}" if n_all == len(rXY) else f"{len(rXY)} of {n_all} drawn"
        ax.plot(rXY[:, 0], rXY[:, 1], "x", color="tab:red", ms=8, mew=1.5,
                label=f"rejected observation, at its point ({count})")
    if ax.get_legend_handles_labels()[0]:
        # below the axes: inside, the legend hides points of the block's corner
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4, fontsize=8,
                  frameon=False)
    _plan_axes(ax)
    caption = (f"check-point residuals: arrows x{arrow_scale:.0f} (plan), colour = dZ "
               "(adjusted - known height)")
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=9)
    return to_png(fig)


def w_histogram_png(w, *, threshold: float | None = None, title: str = "") -> bytes:
    """Histogram of the normalised residuals w (|w| per observation component row) as
    PNG bytes, with the rejection threshold drawn."""
    plt = pyplot()
    a = np.abs(np.asarray(w, float))
    a = a[np.isfinite(a)]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=110)
    if a.size:
        ax.hist(a, bins=min(60, max(10, int(np.sqrt(a.size)))), color="tab:blue",
                edgecolor="white", linewidth=0.4)
    else:
        ax.text(0.5, 0.5, "no normalised residuals computed", ha="center", va="center",
                transform=ax.transAxes)
    if threshold:
        ax.axvline(threshold, color="tab:red", ls="--", lw=1, label=f"threshold {threshold:g}")
        ax.legend(fontsize=8)
    ax.set_xlabel("|w| (normalised residual)")
    ax.set_ylabel("observations")
    ax.set_title(title or "normalised residuals", fontsize=9)
    return to_png(fig)


def photo_rms_png(photos, rms_vx_um, rms_vy_um, *, strips=None, title: str = "") -> bytes:
    """RMS image residuals vx, vy (um) per photo as PNG bytes: horizontal bars, one row per
    photo top down in block order, readable for any block size (at most
    :data:`MAX_PHOTO_LABELS` labels, thinned evenly; the figure at most an A4 page high),
    the strips (``strips``: strip id of each photo) separated and named on the right, the
    legend above the bars."""
    plt = pyplot()
    photos = [str(p) for p in photos]
    n = len(photos)
    height = min(10.0, max(2.4, 0.11 * n + 1.2))
    fig, ax = plt.subplots(figsize=(7.0, height), dpi=110)
    y = np.arange(n)
    per_photo_pt = 72.0 * (height - 1.0) / max(n, 1)
    lw = max(0.4, min(5.0, 0.38 * per_photo_pt))
    off = 0.2
    # hlines draw one collection per series: a bar patch each takes seconds on large blocks
    vx = np.nan_to_num(np.asarray(rms_vx_um, float))
    vy = np.nan_to_num(np.asarray(rms_vy_um, float))
    ax.hlines(y - off, 0, vx, lw=lw, color="tab:blue", label="RMS vx")
    ax.hlines(y + off, 0, vy, lw=lw, color="tab:orange", label="RMS vy")
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_xlim(left=0, right=1.08 * max(float(np.max(vx, initial=0)),
                                         float(np.max(vy, initial=0)), 1e-9))
    step = max(1, math.ceil(n / MAX_PHOTO_LABELS))
    ax.set_yticks(y[::step])
    ax.set_yticklabels(photos[::step], fontsize=max(4.5, min(8.0, 0.9 * per_photo_pt * step)))
    if strips is not None and n:
        strips = [str(s) for s in strips]
        starts = [0] + [i for i in range(1, n) if strips[i] != strips[i - 1]]
        for a, b in zip(starts, starts[1:] + [n]):
            if a:
                ax.axhline(a - 0.5, color="0.5", lw=0.6)
            ax.text(1.01, (a + b - 1) / 2, f"strip {strips[a]}", transform=ax.get_yaxis_transform(),
                    va="center", ha="left", fontsize=7, rotation=90 if b - a > 6 else 0)
    ax.grid(axis="x", color="0.9", lw=0.5)
    ax.set_xlabel("RMS image residual (um)")
    ax.set_ylabel("photo")
    ax.legend(fontsize=8, ncol=2, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    ax.set_title(title or "RMS image residuals per photo (observations kept)", fontsize=9,
                 pad=22)
    return to_png(fig)


MAX_PHOTO_LABELS = 90
"""Most photo labels on :func:`photo_rms_png` (every k-th beyond)."""


MAX_CONTROL_LABELS = 60
"""Most control points labelled on :func:`control_residuals_png` (the largest residuals
and the suspects beyond)."""


def control_residuals_png(*, XY, dXYZ, points, suspect=(), footprints_xy=(),
                          title: str = "") -> bytes:
    """Control-point residuals (adjusted minus known) as a plan plot, PNG bytes: plan
    arrows dX, dY from the known position (one exaggeration, stated, with a key arrow),
    dZ as the colour of a marker (and its value in cm beside the point); suspect or
    rejected points ringed in red.

    Parameters
    ----------
    XY : ndarray, shape (c, 2)
        Known (vertical control: adjusted) X, Y, metres.
    dXYZ : ndarray, shape (c, 3)
        Adjusted minus known, metres (NaN where the role has no coordinate).
    points : sequence of str, shape (c,)
    suspect : sequence of bool, shape (c,)
    footprints_xy : ndarray, shape (n, 4, 2)
        Photo outlines for orientation, metres.
    """
    plt = pyplot()
    from matplotlib.collections import PolyCollection

    XY = np.asarray(XY, float).reshape(-1, 2)
    d = np.asarray(dXYZ, float).reshape(-1, 3)
    fp = np.asarray(footprints_xy, float).reshape(-1, 4, 2)
    fig, ax = plt.subplots(figsize=(9, 7), dpi=110)
    if len(fp):
        ax.add_collection(PolyCollection(fp, facecolors="none", edgecolors="0.85",
                                         linewidths=0.5))
        ax.update_datalim(fp.reshape(-1, 2))
    ax.update_datalim(XY)
    allxy = np.vstack([fp.reshape(-1, 2), XY]) if len(fp) else XY
    width = float(np.ptp(allxy[:, 0])) if len(allxy) else 1.0
    plan = np.all(np.isfinite(d[:, :2]), axis=1)
    lengths = np.hypot(d[plan, 0], d[plan, 1])
    longest = float(np.max(lengths)) if lengths.size else 0.0
    scale = nice_length(0.12 * width / longest, down=True) if longest > 0 else 1.0
    if plan.any():
        q = ax.quiver(XY[plan, 0], XY[plan, 1], scale * d[plan, 0], scale * d[plan, 1],
                      angles="xy", scale_units="xy", scale=1.0, width=0.003, color="k")
        key = nice_length(float(np.percentile(lengths, 90))) if lengths.max() > 0 else 0
        if key > 0:
            ax.quiverkey(q, 0.08, 1.02, scale * key, f"{100 * key:g} cm (plan)",
                         labelpos="E", coordinates="axes", fontproperties={"size": 8})
    dz = d[:, 2]
    hz = np.isfinite(dz)
    lim = float(np.max(np.abs(dz[hz]))) if hz.any() else 0.0
    lim = lim if lim > 0 else 0.01
    sc = ax.scatter(XY[hz, 0], XY[hz, 1], c=100 * dz[hz], cmap="coolwarm",
                    vmin=-100 * lim, vmax=100 * lim, s=36, edgecolors="k", linewidths=0.4,
                    zorder=3)
    if hz.any():
        fig.colorbar(sc, ax=ax, label="dZ (cm)", shrink=0.8)
    ax.plot(XY[~hz, 0], XY[~hz, 1], "s", mfc="none", mec="k", ms=6, zorder=3)
    sus = np.asarray(list(suspect), bool) if len(suspect) else np.zeros(len(XY), bool)
    if sus.any():
        ax.plot(XY[sus, 0], XY[sus, 1], "o", mfc="none", mec="tab:red", ms=13, mew=1.5,
                label="suspect or rejected (w-test)", zorder=4)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), fontsize=8,
                  frameon=False)
    # every point labelled on a block with few control points; beyond
    # MAX_CONTROL_LABELS only the largest residuals and the suspects (thousands of labels
    # are unreadable and took 24 s to draw at 5,000 photos)
    size = np.where(np.isfinite(d), np.abs(d), 0.0).max(axis=1)
    shown = np.arange(len(XY))
    if len(XY) > MAX_CONTROL_LABELS:
        shown = np.union1d(np.argsort(-size, kind="stable")[:MAX_CONTROL_LABELS],
                           np.flatnonzero(sus))[:2 * MAX_CONTROL_LABELS]
    for k in shown:
        z = dz[k]
        label = f"{points[k]}" + (f"\n{100 * z:+.1f}" if np.isfinite(z) else "")
        ax.annotate(label, tuple(XY[k]), xytext=(4, 4), textcoords="offset points",
                    fontsize=6, color="0.2")
    _plan_axes(ax)
    caption = (f"control-point residuals (adjusted - known): arrows x{scale:g} (plan), "
               "colour and number = dZ (cm); squares: plan-only control"
               + (f"; labels: the {MAX_CONTROL_LABELS} largest residuals and the suspects "
                  f"of {len(XY)} points" if len(XY) > MAX_CONTROL_LABELS else ""))
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=9)
    return to_png(fig)


def _plan_axes(ax) -> None:
    """A plan plot's axes: X, Y in metres at equal scale, map coordinates (UTM northings
    of 4.5e6 m) in full, not as an offset of 1e6."""
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
