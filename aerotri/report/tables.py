"""Aligned plain-text tables and summaries for the terminal and the text reports.

Everything ``aerotri`` prints as a table is laid out here: the Table-4 style difference
table of ``strip`` and ``block`` (:func:`format_table`), the block summary and per-point
table (:func:`format_summary`, :func:`format_point_table`), the paper's Table 4
(:func:`format_table4`) and the RO table of ``aerotri ro`` (:func:`format_ro_table`).
Values come in metres, radians and millimetres; the tables show cm, um, degrees and arc
seconds, with the unit in each header.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from aerotri.accuracy import concat, summarize
from aerotri.diagnostics import message_of
from aerotri.relative.elements import ANGLE_MASK, NAMES, photogrammetric_elements

RHO_ARCSEC = 180.0 * 3600.0 / math.pi


def _row(cells, widths, aligns):
    return "  ".join(c.ljust(w) if a == "<" else c.rjust(w)
                     for c, w, a in zip(cells, widths, aligns)).rstrip()


def table(header, rows, aligns=None) -> str:
    """An aligned table: first column left-aligned, the others right-aligned by default.

    Parameters
    ----------
    header : sequence of str
    rows : sequence of sequences (cells are turned into str)
    aligns : sequence of "<" or ">", optional
    """
    aligns = aligns or ["<"] + [">"] * (len(header) - 1)
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(str(r[i])) for r in [list(header)] + rows) for i in range(len(header))]
    out = [_row([str(h) for h in header], widths, aligns),
           _row(["-" * w for w in widths], widths, aligns)]
    out += [_row(r, widths, aligns) for r in rows]
    return "\n".join(out)


def _cm(v, width=6):
    return f"{'-':>{width}}" if v is None or not math.isfinite(v) else f"{100 * v:{width}.1f}"


def format_table(groups: Sequence, *, title: str = "",
                 group_label: str = "strip", columns: Sequence[str] = ("models", "rejected"),
                 total_label: str = "all") -> str:
    """An aligned table laid out like the paper's Table 4 (cm).

    One row per group and a total row: the extra ``columns`` (counts; a list counts its
    length), control residuals n, m_x, m_y, m_z and check-point n, m_x, m_y, m_z,
    max_xy, max_z, all in centimetres.
    """
    groups = list(groups)
    w = max([8, len(group_label), len(total_label)] + [len(str(g.id)) + 1 for g in groups])
    head1 = (f"{'':<{w}}" + "".join(f"{'':>9}" for _ in columns)
             + f" | {'control residuals (cm)':^26} | {'check points (cm)':^41}")
    head2 = (f"{group_label:<{w}}" + "".join(f"{c:>9}" for c in columns)
             + f" | {'n':>4} {'m_x':>6} {'m_y':>6} {'m_z':>6}"
             + f"  | {'n':>4} {'m_x':>6} {'m_y':>6} {'m_z':>6} {'max_xy':>6} {'max_z':>6}")
    lines = ([title] if title else []) + [head1, head2, "-" * len(head2)]

    def row(label, vals, ctrl, chk):
        cells = "".join(f"{(len(v) if isinstance(v, (list, tuple)) else v):>9}"
                        if v is not None else f"{'-':>9}" for v in vals)
        return (f"{label:<{w}}{cells} | {ctrl['n']:>4} {_cm(ctrl['m_x'])} {_cm(ctrl['m_y'])} "
                f"{_cm(ctrl['m_z'])}  | {chk['n']:>4} {_cm(chk['m_x'])} {_cm(chk['m_y'])} "
                f"{_cm(chk['m_z'])} {_cm(chk['max_xy'])} {_cm(chk['max_z'])}")

    for g in groups:
        lines.append(row(str(g.id), [g.extra.get(c) for c in columns], summarize(g.control),
                         summarize(g.check)))
    lines.append("-" * len(head2))
    tot = []
    for c in columns:
        vals = [g.extra.get(c) for g in groups]
        vals = [len(v) if isinstance(v, (list, tuple)) else v for v in vals]
        tot.append(sum(v for v in vals if isinstance(v, (int, float))) if vals else 0)
    lines.append(row(total_label, tot, summarize(concat([g.control for g in groups])),
                     summarize(concat([g.check for g in groups]))))
    return "\n".join(lines) + "\n"


def _f(v, fmt: str, scale: float = 1.0) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    text = format(scale * v, fmt)
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def format_summary(run, report: dict, title: str = "") -> str:
    """The Table-4 style summary of one block run and the adjustment figures.

    ``report`` is the run's :func:`aerotri.report.build.block_report`.
    """
    adj = report["adjustment"]
    text = format_table([run.group()], title=title, group_label="block",
                        columns=("rejected",))
    lines = [text.rstrip("\n")]
    s0 = (f"sigma0 = {_f(adj['sigma0'], '.2f')} ({_f(adj['sigma0_um'], '.1f')} um; a priori "
          f"{_f(adj['image_sigma_apriori_um'], '.1f')} um)")
    rms = (f", RMS image residuals vx {_f(adj['rms_vx_um'], '.1f')} um, vy "
           f"{_f(adj['rms_vy_um'], '.1f')} um" if "rms_vx_um" in adj else "")
    lines.append(f"adjustment: {adj['method']}, {s0}{rms}")
    im = adj["method"] == "independent-models"
    # the redundancy counts coordinates, the observations points (x, y or X, Y, Z each)
    lines.append(f"  redundancy {adj['redundancy']} (coordinates), {adj['observations']} "
                 f"{'model points (X, Y, Z)' if im else 'image points (x, y)'}, "
                 f"{adj['iterations']} iterations ({adj['iterations_total']} in all)"
                 f"{'' if adj['converged'] else ', NOT converged'}, {adj['elapsed_s']:.2f} s")
    chk = report["check_points"]
    if chk["n"]:
        lines.append(f"largest check-point errors: plan {_f(chk['max_xy_m'], '.1f', 100)} cm "
                     f"at {chk['max_xy_point']}, height {_f(chk['max_z_m'], '.1f', 100)} cm "
                     f"at {chk['max_z_point']}")
    pred = report["predicted"]
    if pred.get("check_sX_apriori_m") is not None:
        ap = " ".join(_f(pred[f"check_s{k}_apriori_m"], ".1f", 100) for k in "XYZ")
        po = " ".join(_f(pred[f"check_s{k}_m"], ".1f", 100) for k in "XYZ")
        lines.append(f"predicted check-point sigmas X Y Z (RMS, cm): a posteriori {po}, "
                     f"a priori {ap}")
    where = _model_label(report) if im else (lambda p: p)
    for rj in adj["rejected"]:
        lines.append(f"rejected: point {rj['point']} {'in' if im else 'on'} "
                     f"{where(rj['photo'])} (w = {rj['w']:.1f}, round {rj['round']})")
    if adj["rejected"]:
        for what in ("photo", "point"):
            counts = adj[f"rejected_by_{what}"]
            label = "model" if im and what == "photo" else what
            lines.append(f"rejections by {label}: "
                         + ", ".join(f"{k} ({n})" for k, n in counts.items()))
    if "gnss" in report:
        lines.append(format_gnss(report["gnss"]).rstrip("\n"))
    for w in tuple(adj["initial_warnings"]) + tuple(adj["warnings"]):
        # a note (which start values, which GNSS model and why) is no warning
        sev = w.get("severity", "warning") if isinstance(w, dict) else "warning"
        lines.append(f"{'note' if sev == 'note' else 'warning'}: {message_of(w)}")
    cal = format_calibration(report.get("calibration"))
    return "\n".join(lines) + "\n" + cal + format_verdict(report.get("verdict"))


def format_verdict(verdict: dict | None) -> str:
    """The failures of a result's verdict, one block of lines each (nothing when accepted):
    printed last, where a reader of the terminal looks."""
    if not verdict or verdict.get("status") != "failed":
        return ""
    return "".join(f"RESULT FAILED ({f['code']}): {f['message']}\n"
                   for f in verdict["failures"])


def format_gnss(section: dict) -> str:
    """The GNSS/IMU corrections of a block report's ``gnss`` section: per strip the shift
    (cm) and drift (cm per s or per photo) with their sigmas, the boresight (deg) and the
    largest correlations of the corrections."""
    per = "s" if section["time_unit"] == "s" else "photo"
    lines = [f"GNSS corrections ({section['mode']}): antenna residual RMS X Y Z "
             + " ".join(_f(section[f"gnss_rms_{a}_m"], ".1f", 100) for a in "XYZ")
             + f" cm on {section['gnss_photos']} photos"]
    if section["mode"] != "none":
        drift = section["mode"] == "shift-drift"
        head = ["strip", "sX cm", "sY cm", "sZ cm", "+- X", "+- Y", "+- Z"]
        if drift:
            head += [f"dX cm/{per}", f"dY cm/{per}", f"dZ cm/{per}", "+- X", "+- Y", "+- Z"]
        body = []
        for r in section["strips"]:
            row = [r["strip"]] + [_f(r[f"shift_{a}_m"], ".1f", 100) for a in "XYZ"]
            row += [_f(r[f"shift_{a}_sigma_m"], ".1f", 100) for a in "XYZ"]
            if drift:
                row += [_f(r[f"drift_{a}_m_per_{per}"], ".2f", 100) for a in "XYZ"]
                row += [_f(r[f"drift_{a}_sigma_m_per_{per}"], ".2f", 100) for a in "XYZ"]
            body.append(row)
        widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
        for row in [head] + body:
            lines.append("  " + "  ".join(str(x).rjust(w) for x, w in zip(row, widths)))
    if "boresight_omega_deg" in section:
        names = ("omega", "phi", "kappa")
        lines.append("boresight (deg): " + ", ".join(
            f"{n} {_f(section[f'boresight_{n}_deg'], '.4f')} +- "
            f"{_f(section[f'boresight_{n}_sigma_deg'], '.4f')}" for n in names)
            + "; IMU residual RMS (deg) " + " ".join(
            _f(section[f"imu_rms_{n}_deg"], ".4f") for n in names))
    C = np.array([[np.nan if v is None else v for v in row] for row in section["correlation"]])
    if C.size:
        iu = np.triu_indices(len(C), 1)
        vals = np.abs(C[iu])
        if np.any(np.isfinite(vals)):
            k = int(np.nanargmax(vals))
            a, b = iu[0][k], iu[1][k]
            lines.append(f"largest correlation of the corrections: {section['parameters'][a]} "
                         f"/ {section['parameters'][b]} {C[a, b]:+.2f}")
    return "\n".join(lines) + "\n"


def format_point_table(report: dict) -> str:
    """Check and control points of a block report: adjusted coordinates (m), adjusted
    minus known and the a-posteriori sigmas (cm); tie points are in points.csv."""
    rows = [p for role in ("check", "control", "horizontal", "vertical")
            for p in report["points"] if p["role"] == role]
    head = ["point", "role", "X m", "Y m", "Z m", "dX cm", "dY cm", "dZ cm", "sX cm",
            "sY cm", "sZ cm", "rays"]
    body = [[p["point"], p["role"], _f(p["X_m"], ".3f"), _f(p["Y_m"], ".3f"),
             _f(p["Z_m"], ".3f"), *(_f(p[f"d{k}_m"], ".1f", 100) for k in "XYZ"),
             *(_f(p[f"s{k}_m"], ".1f", 100) for k in "XYZ"), p["rays"]] for p in rows]
    return ("adjusted minus known (cm); sX, sY, sZ: a-posteriori sigmas (cm, a priori "
            "times sigma0)\n" + table(head, body) + "\n")


def format_table4(rows, *, columns: Sequence[str], paper: dict | None = None,
                  title: str = "") -> str:
    """The paper's Table 4 layout, cm, each block with the paper's numbers below it.

    Parameters
    ----------
    rows : sequence of aerotri.pipeline.table4.Table4Row
    columns : sequence of str
        The cells of a row, in order.
    paper : dict, optional
        Block name -> the paper's four (m_x, m_y, m_z) triples, check points, strips.
    """
    paper = paper or {}
    w = 20
    nw = max([10] + [len(r.block) + 2 for r in rows])
    head = f"{'area':<{nw}}{'check':>6}{'strips':>7} |" + "|".join(f"{c:^{w}}" for c in columns)
    sub = (f"{'':<{nw}}{'':>6}{'':>7} |"
           + "|".join(f"{'m_x   m_y   m_z':>{w - 1}} " for _ in columns))
    lines = ([title] if title else []) + [head, sub, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.block:<{nw}}{r.n_check:>6}{r.strips:>7} |"
                     + "|".join(f"{_cm3(r.cells.get(c)):>{w - 1}} " for c in columns))
        p = paper.get(r.block)
        if p is not None:
            # the paper has the first four columns (a self-calibration column has none)
            cells = [_paper3(v) for v in p[:4]] + [""] * (len(columns) - 4)
            lines.append(f"{'  paper':<{nw}}{p[4]:>6}{p[5]:>7} |"
                         + "|".join(f"{c:>{w - 1}} " for c in cells[:len(columns)]))
    lines.append("-" * len(head))
    for r in rows:
        t = ", ".join(f"{c} {s:.1f} s" for c, s in r.seconds.items())
        lines.append(f"{r.block}: {t}")
        s0 = getattr(r, "sigma0", {})
        if s0:
            lines.append(f"{r.block}: sigma0 " + ", ".join(f"{c} {v:.2f}"
                                                           for c, v in s0.items()))
        for c in columns:
            if isinstance(r.cells.get(c), str):
                lines.append(f"{r.block}: {c}: {r.cells[c]}")
        for n in r.notes:
            lines.append(f"{r.block}: {n}")
    return "\n".join(lines) + "\n"


def _model_label(report):
    """``"strip:index"`` of an independent model (0-based, as the adjustment names it) ->
    ``"model 5:0 (photos 5001-5002)"``, its photos from the report's photo rows."""
    by_strip: dict = {}
    for ph in report.get("photos", []):
        by_strip.setdefault(str(ph.get("strip")), []).append(ph["photo"])

    def label(name):
        strip, _, k = str(name).rpartition(":")
        photos = by_strip.get(strip, [])
        if k.isdigit() and int(k) + 1 < len(photos):
            return f"model {name} (photos {photos[int(k)]}-{photos[int(k) + 1]})"
        return f"model {name}"
    return label


def _cm3(s):
    if isinstance(s, str) or s is None:
        return f"{'failed':>17}"
    vals = (s.m_x, s.m_y, s.m_z)
    return "".join(f"{'-':>6}" if v is None or not math.isfinite(v) else f"{100 * v:6.1f}"
                   for v in vals)


def _paper3(v):
    return "".join(f"{x:6g}" for x in v)


def format_angle(rad: float, style: str = "dms") -> str:
    """An angle for the table: d°m's.s" (``dms``), degrees to 0.0001 (``deg``) or arc
    seconds (``arcsec``)."""
    if not math.isfinite(rad):
        return "-"
    sec = rad * RHO_ARCSEC
    if style == "arcsec":
        return f'{sec:.1f}"'
    if style == "deg":
        return f"{math.degrees(rad):.4f}°"
    sign = "-" if sec < 0 else ""
    sec = round(abs(sec), 1)
    d, rem = divmod(sec, 3600.0)
    mnt, s = divmod(rem, 60.0)
    return f"{sign}{int(d)}°{int(mnt):02d}'{s:04.1f}\""


OPK_NAMES = ("omega", "phi", "kappa", "b_y", "b_z")
"""Columns of the RO table with ``elements="opk"``."""


def format_ro_table(models, style: str = "dms",
                    elements: str = "method") -> tuple[list[str], list[list]]:
    """Header and rows of the RO table: elements with sigmas, iterations, sigma0, rejected.

    ``elements="method"``: the elements of the RO's own system (alpha, omega, kappa of the
    method's rotation; b_y, b_z fractions of b_x).  ``elements="opk"``: omega, phi, kappa
    of the right photo relative to the left (``Rx Ry Rz``) and b_y, b_z in the left
    photo's frame, as textbooks and RO test sets publish the dependent elements.
    """
    if not models:
        return [], []
    if elements == "opk":
        names, mask = OPK_NAMES, (True, True, True, False, False)
    else:
        system = models[0].result.system
        names, mask = NAMES[system], ANGLE_MASK[system]
    header = ["strip", "left", "right", "pts"]
    for name, is_angle in zip(names, mask):
        header += [name, "±" + ("\"" if is_angle else "")]
    header += ["iter", "sigma0 um", "rejected"]
    rows = []
    for mr in models:
        r = mr.result
        row = [mr.strip, mr.left, mr.right, str(len(mr.point_ids))]
        if not r.ok:
            rows.append(row + ["-"] * (len(header) - len(row) - 1) + ["FAILED: " + r.reason])
            continue
        if elements == "opk":
            el, sg = photogrammetric_elements(r)
            vals = [(math.radians(el[k]) if a else el[k], math.radians(sg[k]) if a else sg[k])
                    for k, a in zip(("omega_deg", "phi_deg", "kappa_deg", "b_y_bx", "b_z_bx"),
                                    mask)]
        else:
            vals = [(r.elements[n], r.sigmas[n]) for n in names]
        for (v, s), is_angle in zip(vals, mask):
            if is_angle:
                row += [format_angle(v, style),
                        f"{s * RHO_ARCSEC:.1f}" if math.isfinite(s) else "-"]
            else:
                row += [f"{v:.5f}", f"{s:.5f}" if math.isfinite(s) else "-"]
        rej = ", ".join(f"{p} ({r.rejected_residuals_mm[p] * 1000:.0f} um)"
                        for p in r.rejected) or "-"
        s0 = f"{r.sigma0_mm * 1000:.1f}" if math.isfinite(r.sigma0_mm) else "-"
        rows.append(row + [str(r.iterations) + ("" if r.converged else "!"), s0, rej])
    return header, rows


def _gs(v, fmt=".4g"):
    return "-" if v is None else format(v, fmt)


def format_calibration(section) -> str:
    """The additional parameters of every camera as text tables ("" without)."""
    if not section:
        return ""
    out = []
    for cam in section:
        pd = cam["principal_distance_mm"]
        s = cam["principal_distance_sigma_mm"]
        head = (f"self-calibration, camera {cam['camera']}: {cam['model']} (r0 "
                f"{cam['r0_mm']:g} mm, grid b {cam['b_mm']:g} mm); principal distance "
                f"{pd:.4f} mm" + (f" +- {s:.4f}" if s is not None else " (a priori)"))
        rows = []
        for p in cam["parameters"]:
            c = p.get("conventional") or {}
            rows.append([p["name"], _gs(p["value"]), _gs(p["sigma"], ".2g"),
                         c.get("name", ""), _gs(c.get("value"), ".6g"),
                         _gs(c.get("sigma"), ".2g"), c.get("unit", ""), _gs(p["t"], ".1f"),
                         f"{_gs(p['max_corr_ap'], '.2f')} {p['max_corr_ap_with'] or ''}".strip(),
                         f"{_gs(p['max_corr_eo'], '.2f')} {p['max_corr_eo_with'] or ''}".strip(),
                         p["flag"] or "ok"])
        lines = [head]
        if rows:
            lines.append(table(["param", "normalised", "sigma", "conv.", "value", "sigma",
                                "unit", "t", "max corr AP", "max corr EO", "test"],
                               rows).rstrip("\n"))
            strong = cam.get("strong_correlations") or []
            lines.append("  normalised: k, p by r0, b dimensionless (docs/camera.md); strong "
                         "correlations (|rho| > 0.9): " + (", ".join(
                             f"{c['a']}/{c['b']} {c['rho']:+.2f}" for c in strong) or "none"))
        else:
            lines.append("  no parameter left")
        for d in cam["dropped"]:
            why = d["reason"]
            if d.get("correlated_with"):
                why += f" ({d['correlated_with']}, {_gs(d['correlation'], '.2f')})"
            c = d.get("conventional") or {}
            conv = (f" = {c['name']} {_gs(c.get('value'), '.6g')} +- "
                    f"{_gs(c.get('sigma'), '.2g')} {c['unit']}" if c else "")
            lines.append(f"  dropped {d['name']}: {_gs(d['value'])} +- "
                         f"{_gs(d['sigma'], '.2g')}{conv} (t {_gs(d['t'], '.1f')}), {why}")
        out.append("\n".join(lines))
    return "\n".join(out) + "\n"
