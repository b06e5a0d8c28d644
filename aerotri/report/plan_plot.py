"""PNG map of a pre-analysis: predicted sigmas and reliability over the block.

matplotlib is imported lazily with the Agg backend; the figure is rendered to memory and
written atomically.
"""

from __future__ import annotations

import io

import numpy as np

from aerotri.io.atomic import atomic_write_bytes

_MARKERS = {"control": "^", "horizontal": "s", "vertical": "o", "check": "D", "tie": "."}


def plot_plan(path, *, footprints_xy, XY_m, roles, sigma_m, r_min, title: str = ""):
    """Write three maps side by side: predicted sigma_XY = sqrt(sX^2 + sY^2) and sigma_Z
    (cm), and the smallest redundancy number of each point.

    Parameters
    ----------
    path : str or Path
    footprints_xy : ndarray, shape (n, 4, 2)
        Photo outlines on the ground, metres.
    XY_m : ndarray, shape (k, 2)
    roles : sequence of str, shape (k,)
        Marker per role (control triangles, check diamonds, ...).
    sigma_m : ndarray, shape (k, 3)
    r_min : ndarray, shape (k,)
    title : str
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    fp = np.asarray(footprints_xy, float).reshape(-1, 4, 2)
    XY = np.asarray(XY_m, float).reshape(-1, 2)
    s = np.asarray(sigma_m, float).reshape(-1, 3)
    roles = np.array(list(roles), dtype=object)
    panels = (("sigma_XY (cm)", 100 * np.hypot(s[:, 0], s[:, 1]), "viridis"),
              ("sigma_Z (cm)", 100 * s[:, 2], "viridis"),
              ("smallest redundancy number", np.asarray(r_min, float), "magma"))
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.5), dpi=100)
    for ax, (label, val, cmap) in zip(axes, panels):
        ax.add_collection(PolyCollection(fp, facecolors="none", edgecolors="0.8",
                                         linewidths=0.5))
        ok = np.isfinite(val)
        if ok.any():
            vmin, vmax = float(np.nanmin(val[ok])), float(np.nanmax(val[ok]))
            sc = None
            for role, mk in _MARKERS.items():
                sel = ok & (roles == role)
                if sel.any():
                    sc = ax.scatter(XY[sel, 0], XY[sel, 1], c=val[sel], cmap=cmap, vmin=vmin,
                                    vmax=vmax, marker=mk, s=36 if role != "tie" else 14,
                                    edgecolors="k" if role != "tie" else "none",
                                    linewidths=0.4, label=role)
            if sc is not None:
                fig.colorbar(sc, ax=ax, label=label, shrink=0.8)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.ticklabel_format(useOffset=False, style="plain")
        ax.set_xlabel("X (m)")
        ax.set_title(label, fontsize=9)
    axes[0].set_ylabel("Y (m)")
    axes[0].legend(loc="lower right", fontsize=7)
    caption = "pre-analysis: a-priori sigmas (sigma0 = 1) and redundancy numbers"
    fig.suptitle(f"{title}\n{caption}" if title else caption, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
