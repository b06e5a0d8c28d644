"""The control-reduction study: check-point accuracy against the control layout, with and
without GNSS and its per-strip corrections (``aerotri study --table gnss``).

Blocks of the sample areas' geometry (the Table 4 presets) are simulated with GNSS antenna
positions that drift (:data:`GNSS_ERRORS`) under six control layouts: ``strip`` (the
sample areas' dense control: both ends and the middle of every strip), ``block`` (the
classical block control: plan control on the perimeter every 2 bases, height chains across
the strips every 4 bases), ``corners-chains`` (4 full corner points plus height control at
both ends of every strip), ``corners`` (the 4 corners alone), and these two sparse ones
with two cross strips flown over the first and last photo columns (``corners+cross``,
``corners-chains+cross``; same seed, so the normal strips, their GNSS errors and the check
points are those of the other layouts).  Each is adjusted by the bundle without GNSS and
with ``--gnss none``, ``shift``, ``shift-drift``, and ``shift-drift`` with self-calibration
of the presets' radial distortion and film affinity (:data:`CALIBRATE`); the paper's
Table 4 block column is the no-GNSS baseline.  A run the geometry refuses (no GNSS on 4
corners: chaining cannot orient any strip) is a cell with its reason.  The sparse layouts
are compared with the dense ones without GNSS.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aerotri.adjust.selfcal import SelfCalOptions
from aerotri.diagnostics import with_code
from aerotri.errors import AerotriError
from aerotri.pipeline.block import run_block
from aerotri.pipeline.table4 import PAPER_TABLE4
from aerotri.simulation import preset, simulate

LAYOUTS = ("strip", "block", "corners-chains", "corners", "corners+cross",
           "corners-chains+cross")
"""Control layouts of the study (``aerotri simulate --control``; ``+cross``: with the two
cross strips at the block ends, ``--cross-strips 2``)."""
CROSS_SUFFIX = "+cross"
VARIANTS = ("no GNSS", "none", "shift", "shift-drift", "shift-drift+cal")
"""Adjustments: without gnss.csv, then ``--gnss`` none, shift, shift-drift, and
shift-drift with self-calibration of the presets' systematic image errors
(:data:`CALIBRATE`)."""
CALIBRATE = "brown:k1,b1"
"""``--calibrate`` of the ``+cal`` variant: the radial distortion and the film affinity the
presets simulate (``k1_per_mm2``, ``film_affinity``)."""
GNSS_ERRORS = {"gnss": True, "gnss_sigma_xy_m": 0.05, "gnss_sigma_z_m": 0.08,
               "gnss_shift_m": 0.3, "gnss_drift_m_per_s": 0.005,
               "gnss_lever_arm_m": (0.0, 0.0, 1.5)}
"""The simulated GNSS: 5 / 8 cm noise, per-strip shifts of 30 cm and drifts of 5 mm/s
(sigmas per axis: 0.2 m over the 45 s from the middle of a 12-photo strip to its end at
70 m/s), an antenna 1.5 m above the camera."""


@dataclass(frozen=True)
class GnssCell:
    """One adjustment of the study: check-point RMS (metres) or the reason it could not
    run; ``warned`` when aerotri said the corrections are weakly determined."""

    area: str
    layout: str
    variant: str
    m_x: float = float("nan")
    m_y: float = float("nan")
    m_z: float = float("nan")
    n_check: int = 0
    warned: bool = False
    refused: str = ""
    refused_code: str = ""


def gnss_study(areas=("area1", "area5"), seed_offset: int = 0, progress=None) -> list[GnssCell]:
    """Run the study on the given presets; returns one :class:`GnssCell` per area, layout
    and variant (:data:`LAYOUTS` x :data:`VARIANTS`)."""
    out = []
    for area in areas:
        for layout in LAYOUTS:
            control = layout.removesuffix(CROSS_SUFFIX)
            cfg = preset(area, control=control, seed=preset(area).seed + seed_offset,
                         cross_strips=2 if layout.endswith(CROSS_SUFFIX) else 0,
                         **GNSS_ERRORS)
            block = simulate(cfg).block
            for variant in VARIANTS:
                if progress is not None:
                    progress(f"{area} {layout} {variant}")
                b = replace(block, navigation=None) if variant == "no GNSS" else block
                cal = variant.endswith("+cal")
                try:
                    run = run_block(b, gnss=None if variant == "no GNSS"
                                    else variant.removesuffix("+cal"),
                                    calibrate=SelfCalOptions(spec=CALIBRATE) if cal else None
                                    ).accepted()
                except AerotriError as e:
                    out.append(GnssCell(area, layout, variant, refused=str(e),
                                        refused_code=e.code))
                    continue
                except RuntimeError as e:
                    # gtsam's IndeterminateSystemException: the self-calibration's
                    # marginals on 4 corners alone (a cell of the table, not a crash)
                    out.append(GnssCell(area, layout, variant,
                                        refused=str(e).strip().splitlines()[0]))
                    continue
                a = run.accuracy
                warned = bool(with_code(run.result.warnings, "gnss.weak_correction"))
                out.append(GnssCell(area, layout, variant, a.m_x, a.m_y, a.m_z, a.n, warned))
    return out


def format_gnss_study(cells) -> str:
    """The study's table: rows area x layout, columns the variants (m_x m_y m_z in cm;
    ``w`` marks a weak-correction warning, ``--`` a refused run), the paper's Table 4
    block (with weights) beside each area."""
    lines = ["Control reduction with GNSS: check-point RMS m_x m_y m_z (cm), bundle; "
             "GNSS simulated with per-strip shift and drift",
             f"{'area':6} {'control':20} " + " ".join(f"{v:>18}" for v in VARIANTS)
             + "   paper Table 4 block"]
    for area in dict.fromkeys(c.area for c in cells):
        paper = PAPER_TABLE4.get(area)
        for layout in LAYOUTS:
            row = [c for c in cells if c.area == area and c.layout == layout]
            if not row:
                continue
            txt = []
            for v in VARIANTS:
                c = next((c for c in row if c.variant == v), None)
                if c is None or c.refused:
                    txt.append(f"{'--':>18}")
                else:
                    s = " ".join(f"{100 * m:5.1f}" for m in (c.m_x, c.m_y, c.m_z))
                    txt.append(f"{s + (' w' if c.warned else '  '):>18}")
            base = (" ".join(f"{m:5.1f}" for m in paper[2]) if paper and layout == "strip"
                    else "")
            lines.append(f"{area:6} {layout:20} " + " ".join(txt) + f"   {base}")
    lines.append("w: aerotri warned that the per-strip corrections are weakly determined"
                 + ("; --: refused (the reason is in the JSON)" if any(c.refused for c in cells)
                    else ""))
    return "\n".join(lines) + "\n"


def cells_as_dicts(cells) -> list[dict]:
    """JSON rows (metres; None for refused runs)."""
    def f(v):
        return None if not np.isfinite(v) else float(v)

    return [{"area": c.area, "control": c.layout, "gnss": c.variant, "m_x_m": f(c.m_x),
             "m_y_m": f(c.m_y), "m_z_m": f(c.m_z), "n_check": c.n_check,
             "weak_corrections_warned": c.warned, "refused": c.refused or None,
             "refused_code": c.refused_code or None}
            for c in cells]
