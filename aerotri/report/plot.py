"""PNG plots of a block report: check-point residual vectors over the photo footprints and
the control, the histogram of normalised residuals, the RMS image residuals per photo.

matplotlib is imported lazily with the Agg backend (no display needed); each figure is
rendered to memory (``*_png`` functions return the PNG bytes, for the inline images of
report.html; :mod:`aerotri.pipeline.report` writes them atomically).
"""

from __future__ import annotations

import io

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    _pyplot().close(fig)
    return buf.getvalue()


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
    plt = _pyplot()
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
    # map coordinates (UTM northings of 4.5e6 m) in full, not as an offset of 1e6
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    caption = (f"check-point residuals: arrows x{arrow_scale:.0f} (plan), colour = dZ "
               "(adjusted - known height)")
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=9)
    return _png(fig)


def w_histogram_png(w, *, threshold: float | None = None, title: str = "") -> bytes:
    """Histogram of the normalised residuals w (|w| per observation component row) as
    PNG bytes, with the rejection threshold drawn."""
    plt = _pyplot()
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
    return _png(fig)


def photo_rms_png(photos, rms_vx_um, rms_vy_um, *, title: str = "") -> bytes:
    """Bar chart of the RMS image residuals vx, vy (um) per photo as PNG bytes."""
    plt = _pyplot()
    n = len(photos)
    fig, ax = plt.subplots(figsize=(max(6.0, min(18.0, 0.12 * n + 2)), 3.2), dpi=110)
    x = np.arange(n)
    width_pt = max(1.0, min(6.0, 400.0 / max(n, 1)))
    # vlines draw one collection per series: bars (one patch each) take seconds for a
    # block of a few hundred photos
    ax.vlines(x - 0.2, 0, np.nan_to_num(np.asarray(rms_vx_um, float)), lw=width_pt,
              color="tab:blue", label="vx")
    ax.vlines(x + 0.2, 0, np.nan_to_num(np.asarray(rms_vy_um, float)), lw=width_pt,
              color="tab:orange", label="vy")
    ax.set_ylim(bottom=0)
    ax.set_xlim(-1, n)
    step = max(1, n // 40)
    ax.set_xticks(x[::step])
    ax.set_xticklabels([str(p) for p in list(photos)[::step]], rotation=90, fontsize=7)
    ax.set_ylabel("RMS image residual (um)")
    ax.set_xlabel("photo")
    ax.set_title(title or "RMS image residuals per photo", fontsize=9)
    ax.legend(fontsize=8)
    return _png(fig)
