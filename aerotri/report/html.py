"""report.html of ``aerotri block --report DIR``: one self-contained page.

The page holds its CSS and its images (PNG as base64 ``data:`` URIs) inline and loads
nothing from the network, so it can be mailed or archived alone.  Every name and text
from the block or the report (point, photo, strip, block names, warnings, the command
line) goes through :func:`html.escape`: a point named ``<script>`` shows as text.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence

from aerotri.diagnostics import message_of

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5em auto;
       max-width: 1150px; color: #222; padding: 0 1em; }
h1 { font-size: 1.45em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
p.meta { color: #555; font-size: 0.85em; margin-top: 0; }
table { border-collapse: collapse; font-size: 0.82em; margin: 0.4em 0 0.8em; }
th, td { border: 1px solid #ddd; padding: 2px 7px; }
th { background: #f2f2f2; text-align: center; }
td.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr:nth-child(even) td { background: #fafafa; }
.scroll { max-height: 26em; overflow-y: auto; display: inline-block; }
img { max-width: 100%; border: 1px solid #eee; }
.warn { color: #8a4b00; }
.failed { border: 3px solid #b00020; padding: 0 1em; margin: 1em 0; color: #b00020; }
code { font-size: 0.95em; }
.sus td { background: #fde8e8 !important; }
""" + """
@media print {
  @page { size: A4; margin: 12mm 10mm; }
  body { max-width: none; margin: 0; padding: 0; font-size: 9pt; }
  .scroll { max-height: none !important; overflow: visible !important; display: block; }
  section { break-before: page; }
  section.first { break-before: auto; }
  h2 { break-after: avoid; margin-top: 0.4em; }
  table { font-size: 7.5pt; }
  table.wide { font-size: 6.4pt; }
  th, td { padding: 1px 4px; }
  thead { display: table-header-group; }
  tr, img { break-inside: avoid; }
  img { max-width: 100%; max-height: 250mm; width: auto; height: auto; border: none; }
}
"""
PRINT_CSS_MARK = "@media print"
"""Where the print rules start (tests/report: every table row on paper)."""


def esc(v) -> str:
    """Text of any value, HTML-escaped (quotes too)."""
    return html.escape("" if v is None else str(v), quote=True)


def _num(v, fmt: str, scale: float = 1.0) -> str:
    if v is None or isinstance(v, str):
        return esc(v if v is not None else "-")
    try:
        x = float(v) * scale
    except (TypeError, ValueError):
        return esc(v)
    if not math.isfinite(x):
        return "-"
    text = format(x, fmt)
    # a value that rounds to zero is shown as 0, not -0
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def html_table(header: Sequence[str], rows: Sequence[Sequence], *, table_id: str,
               numeric: Sequence[bool] | None = None, scroll: bool = False,
               wide: bool = False, marked: Sequence[bool] | None = None) -> str:
    """A table; cells are escaped strings (format numbers before).  ``scroll``: in a box
    of 26 lines on screen (every row prints: the print CSS opens the box); ``wide``: the
    small print type of a table of many columns; ``marked``: rows shaded red."""
    numeric = numeric or [False] * len(header)
    marked = marked or [False] * len(rows)
    cls = ' class="wide"' if wide else ""
    out = [f'<table id="{esc(table_id)}"{cls}><thead><tr>'
           + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr></thead><tbody>"]
    for r, m in zip(rows, marked):
        out.append(('<tr class="sus">' if m else "<tr>")
                   + "".join(f'<td class="n">{esc(c)}</td>' if n else f"<td>{esc(c)}</td>"
                             for c, n in zip(r, numeric)) + "</tr>")
    out.append("</tbody></table>")
    text = "".join(out)
    return f'<div class="scroll">{text}</div>' if scroll else text


def png_img(data: bytes, alt: str) -> str:
    """An inline PNG image."""
    return (f'<img alt="{esc(alt)}" src="data:image/png;base64,'
            f'{base64.b64encode(data).decode("ascii")}">')


def _points_table(points, roles, table_id):
    rows = [p for p in points if p["role"] in roles]
    head = ["point", "role", "X (m)", "Y (m)", "Z (m)", "dX (cm)", "dY (cm)", "dZ (cm)",
            "sX (cm)", "sY (cm)", "sZ (cm)", "rays"]
    body = [[p["point"], p["role"], _num(p["X_m"], ".3f"), _num(p["Y_m"], ".3f"),
             _num(p["Z_m"], ".3f"), *(_num(p[f"d{k}_m"], ".1f", 100) for k in "XYZ"),
             *(_num(p[f"s{k}_m"], ".1f", 100) for k in "XYZ"), p["rays"]] for p in rows]
    return html_table(head, body, table_id=table_id, numeric=[False, False] + [True] * 10,
                      scroll=len(body) > 25)


def _stats_table(rep):
    head = ["points", "n", "m_x (cm)", "m_y (cm)", "m_z (cm)", "mean X (cm)", "mean Y (cm)",
            "mean Z (cm)", "max plan (cm)", "at", "max height (cm)", "at"]
    body = []
    for label, key in (("control", "control_points"), ("check", "check_points")):
        s = rep[key]
        body.append([label, s["n"], *(_num(s[f"m_{k}_m"], ".1f", 100) for k in "xyz"),
                     *(_num(s[f"mean_{k}_m"], ".1f", 100) for k in "xyz"),
                     _num(s["max_xy_m"], ".1f", 100), s.get("max_xy_point") or "-",
                     _num(s["max_z_m"], ".1f", 100), s.get("max_z_point") or "-"])
    return html_table(head, body, table_id="accuracy",
                      numeric=[False] + [True] * 8 + [False, True, False])


def _gnss_html(g) -> str:
    """The GNSS/IMU corrections of the ``gnss`` section (cm, cm per s or photo, deg)."""
    per = "s" if g["time_unit"] == "s" else "photo"
    out = [f"<h2>GNSS corrections ({esc(g['mode'])})</h2>",
           '<p class="meta">antenna residual RMS X Y Z '
           + " ".join(_num(g[f"gnss_rms_{a}_m"], ".1f", 100) for a in "XYZ")
           + f" cm on {g['gnss_photos']} photos</p>"]
    if g["mode"] != "none":
        head = ["strip"] + [f"shift {a} (cm)" for a in "XYZ"] + [f"+- {a}" for a in "XYZ"]
        head += [f"drift {a} (cm/{per})" for a in "XYZ"] + [f"+- {a}" for a in "XYZ"]
        rows = [[r["strip"], *(_num(r[f"shift_{a}_m"], ".1f", 100) for a in "XYZ"),
                 *(_num(r[f"shift_{a}_sigma_m"], ".1f", 100) for a in "XYZ"),
                 *(_num(r[f"drift_{a}_m_per_{per}"], ".2f", 100) for a in "XYZ"),
                 *(_num(r[f"drift_{a}_sigma_m_per_{per}"], ".2f", 100) for a in "XYZ")]
                for r in g["strips"]]
        out.append(html_table(head, rows, table_id="gnss",
                              numeric=[False] + [True] * 12))
    if "boresight_omega_deg" in g:
        out.append('<p class="meta">boresight (deg): ' + ", ".join(
            f"{n} {_num(g[f'boresight_{n}_deg'], '.4f')} +- "
            f"{_num(g[f'boresight_{n}_sigma_deg'], '.4f')}"
            for n in ("omega", "phi", "kappa")) + "</p>")
    return "".join(out)


def _calibration_parts(section) -> list[str]:
    """The self-calibration's parameters, normalised and in the conventional units, the
    strong correlations and the dropped parameters (none without)."""
    out = []
    for cam in section or ():
        out.append(f"<h2>Self-calibration, camera {esc(cam['camera'])}: {esc(cam['model'])}"
                   "</h2>")
        out.append(f'<p class="meta">r0 {_num(cam["r0_mm"], "g")} mm, grid b '
                   f'{_num(cam["b_mm"], "g")} mm; principal distance '
                   f'{_num(cam["principal_distance_mm"], ".4f")} mm'
                   + (f' +- {_num(cam["principal_distance_sigma_mm"], ".4f")}'
                      if cam.get("principal_distance_sigma_mm") is not None
                      else " (a priori)") + "</p>")
        rows = []
        for p in cam["parameters"]:
            c = p.get("conventional") or {}
            rows.append([p["name"], _num(p["value"], ".4g"), _num(p["sigma"], ".2g"),
                         p["unit"], c.get("name", ""), _num(c.get("value"), ".6g"),
                         _num(c.get("sigma"), ".2g"), c.get("unit", ""), _num(p["t"], ".1f"),
                         f"{_num(p['max_corr_ap'], '.2f')} {p.get('max_corr_ap_with') or ''}",
                         f"{_num(p['max_corr_eo'], '.2f')} {p['max_corr_eo_with'] or ''}",
                         p["flag"] or "ok"])
        out.append(html_table(["parameter", "value", "sigma", "unit", "conventional",
                               "value", "sigma", "unit", "t", "max corr AP", "max corr EO",
                               "test"], rows, table_id="calibration",
                              numeric=[False, True, True, False, False, True, True, False,
                                       True, False, False, False], wide=True))
        strong = cam.get("strong_correlations") or []
        out.append('<p class="meta">strong correlations (|rho| &gt; 0.9) between the '
                   "parameters: " + (esc(", ".join(f"{c['a']} / {c['b']} {c['rho']:+.2f}"
                                                   for c in strong)) or "none")
                   + "; t = value / sigma (significant above 3)</p>")
        if cam["dropped"]:
            out.append("<p class=\"meta\">dropped: " + esc("; ".join(
                f"{d['name']} (t {_num(d['t'], '.1f')}, {d['reason']})"
                for d in cam["dropped"])) + "</p>")
    return out


def render_report_html(report: Mapping, images: Mapping[str, bytes], *,
                       title: str = "", notes: Sequence = ()) -> str:
    """report.html of a block report.

    Parameters
    ----------
    report : mapping
        :func:`aerotri.report.build.block_report`.
    images : mapping of str to bytes
        PNG figures by key: ``residuals`` (check-point vectors over the footprints),
        ``control_residuals``, ``w_histogram``, ``photo_rms``, ``image_residuals`` (per
        photo, over the frame), ``image_residual_field`` (mean field of each camera); a
        missing key leaves its figure out.
    title : str
        One line describing the run (options).
    notes : sequence of Diagnostic or str
        Notes of writing the report directory (block.gpkg without a CRS, or not written).

    Each group of sections is a ``<section>``: on paper each starts a page (print CSS).
    """
    parts = _head(report, title)
    sections = [_failed_banner(report) + _summary(report) + _predicted(report),
                _calibration_parts(report.get("calibration")),
                _control(report, images), _check(report, images),
                _photo_residuals(report, images), _residuals(report, images),
                [_gnss_html(report["gnss"])] if "gnss" in report else [],
                _exterior(report), _warnings(report)]
    first = True
    for body in sections:
        if body:
            parts.append('<section class="first">' if first else "<section>")
            parts += body
            parts.append("</section>")
            first = False
    parts.append('<p class="meta">Every adjusted point, photo and observation: points.csv, '
                 "exterior.csv, observations.csv and report.json beside this file; the GIS "
                 "layers: block.gpkg (fields and units: docs/outputs.md).</p>")
    parts += [f'<p class="meta">note: {esc(message_of(n))}</p>' for n in notes]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _head(report, title) -> list[str]:
    """The document head, the title and the line of provenance."""
    prov = report.get("provenance") or {}
    inp = prov.get("input") or {}
    return ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
            f"<title>aerotri block report: {esc(report['block'])}</title>",
            f"<style>{CSS}</style></head><body>",
            f"<h1>Block adjustment of {esc(report['block'])}</h1>",
            f'<p class="meta">{esc(title)}<br>aerotri {esc(prov.get("version"))}, '
            f'{esc(prov.get("created_utc"))}; command <code>{esc(prov.get("command"))}</code>'
            + (f"<br>input {esc(inp.get('path'))}, sha256 <code>{esc(inp.get('sha256'))}"
               "</code>" if inp else "")
            + (f"<br>CRS {esc(report.get('crs'))}" if report.get("crs") else "")
            + "</p>"]


def _failed_banner(report) -> list[str]:
    """A failed result says so first, whole (docs/outputs.md, the verdict)."""
    v = report.get("verdict") or {}
    if v.get("status") != "failed":
        return []
    return ['<div class="failed"><h2>RESULT FAILED</h2><p>This adjustment was computed but '
            "is not acceptable; its numbers below are shown to find the cause, not to be "
            "used.</p><ul>"
            + "".join(f"<li><code>{esc(f['code'])}</code>: {esc(f['message'])}</li>"
                      for f in v.get("failures", ())) + "</ul></div>"]


def _summary(report) -> list[str]:
    """The adjustment's figures and the point statistics."""
    adj = report["adjustment"]
    parts = ["<h2>Summary</h2>"]
    v = report.get("verdict") or {}
    status = v.get("status")
    summ = [("verdict", "-" if status is None else "accepted" if status == "accepted"
             else "FAILED (" + ", ".join(f["code"] for f in v.get("failures", ())) + ")"),
            ("method", adj["method"]),
            ("sigma0 (a posteriori, ratio)", _num(adj["sigma0"], ".3f")),
            ("sigma0 (um in the image)", _num(adj["sigma0_um"], ".1f")),
            ("a-priori image sigma (um)", _num(adj["image_sigma_apriori_um"], ".1f"))]
    if "rms_vx_um" in adj:
        summ += [("RMS image residual vx (um)", _num(adj["rms_vx_um"], ".1f")),
                 ("RMS image residual vy (um)", _num(adj["rms_vy_um"], ".1f"))]
    summ += [("redundancy", adj["redundancy"]), ("observations", adj["observations"]),
             ("iterations (all rounds)", f"{adj['iterations']} ({adj['iterations_total']})"),
             ("converged", "yes" if adj["converged"] else "NO"),
             ("robust kernel", adj["robust"]), ("rejected observations", len(adj["rejected"])),
             ("photos", len(report["photos"])), ("points", len(report["points"])),
             ("point sigmas computed", adj.get("computed", {}).get("point_sigmas", "-"))]
    parts.append(html_table(["quantity", "value"], summ, table_id="summary",
                            numeric=[False, True]))
    parts.append(_stats_table(report))
    return parts


def _predicted(report) -> list[str]:
    """Predicted against empirical accuracy of the check points."""
    pred = report["predicted"]
    parts = ["<h2>Predicted against empirical accuracy (check points)</h2>"]
    parts.append(html_table(
        ["axis", "a-priori sigma (cm)", "a-posteriori sigma (cm)", "empirical RMS (cm)"],
        [[k, _num(pred[f"check_s{k}_apriori_m"], ".1f", 100),
          _num(pred[f"check_s{k}_m"], ".1f", 100),
          _num(pred[f"check_m{k.lower()}_m"], ".1f", 100)] for k in "XYZ"],
        table_id="predicted", numeric=[False, True, True, True]))
    parts.append('<p class="meta">sigmas: RMS over the check points of the marginal '
                 "standard deviations (a posteriori = a priori times sigma0); empirical: "
                 "RMS of adjusted minus known.</p>")
    return parts


def _control(report, images) -> list[str]:
    """The control points: their table, the residual arrows and the w-test of each."""
    parts = ["<h2>Control points</h2>",
             _points_table(report["points"], ("control", "horizontal", "vertical"),
                           "control")]
    if "control_residuals" in images:
        parts.append(png_img(images["control_residuals"], "control-point residual arrows"))
    tests = report.get("control_tests") or []
    if tests:
        parts.append("<h2>Control points: w-test of the known coordinates</h2>")
        head = ["point", "role", "dX (cm)", "dY (cm)", "dZ (cm)", "w X", "w Y", "w Z",
                "r X", "r Y", "r Z", "verdict"]
        body = [[t["point"], t["role"], *(_num(t[f"d{k}_m"], ".1f", 100) for k in "XYZ"),
                 *(_num(t[f"w_{k}"], ".2f") for k in "XYZ"),
                 *(_num(t[f"r_{k}"], ".2f") for k in "XYZ"), _verdict(t)] for t in tests]
        parts.append(html_table(head, body, table_id="control_tests",
                                numeric=[False, False] + [True] * 9 + [False],
                                scroll=len(body) > 25,
                                marked=[t["suspect"] or bool(t["rejected"]) for t in tests]))
        parts.append('<p class="meta">w: normalised residual of the known coordinate '
                     "(Pope's tau with the control's own variance component), r: its "
                     "redundancy number (docs/reliability.md); red: suspect or rejected.</p>")
    return parts


def _verdict(t) -> str:
    if t["rejected"]:
        return f"{t['rejected']} rejected" + ("" if t["kept"] else ", point left out")
    return "SUSPECT" if t["suspect"] else "ok"


def _check(report, images) -> list[str]:
    """The check points: the residual vectors' figure and their table."""
    parts = ["<h2>Check points</h2>"]
    if "residuals" in images:
        parts.append(png_img(images["residuals"], "check-point residual vectors"))
    parts.append(_points_table(report["points"], ("check",), "check"))
    return parts


def _residuals(report, images) -> list[str]:
    """The histogram of normalised residuals and the rejected observations."""
    parts = ["<h2>Normalised residuals</h2>"]
    if "w_histogram" in images:
        parts.append(png_img(images["w_histogram"], "histogram of normalised residuals"))
    else:
        parts.append("<p>not computed by this adjustment (observations.csv leaves w "
                     "empty)</p>")
    parts.append("<h2>Rejected observations</h2>")
    rej = report["adjustment"]["rejected"]
    if rej:
        parts.append(html_table(["photo / model", "point", "w", "round"],
                                [[r["photo"], r["point"], _num(r["w"], ".1f"), r["round"]]
                                 for r in rej], table_id="rejected",
                                numeric=[False, False, True, True]))
    else:
        parts.append('<p id="rejected">none</p>')
    return parts


def _photo_residuals(report, images) -> list[str]:
    """RMS image residuals per photo (figure) and per strip (table), the residual vectors
    over the frame of the photos and the mean residual field of each camera."""
    parts = ["<h2>Image residuals per photo and strip</h2>"]
    if "photo_rms" in images:
        parts.append(png_img(images["photo_rms"], "RMS image residuals per photo"))
    if report.get("strips"):
        parts.append(html_table(
            ["strip", "observations", "rejected", "RMS vx (um)", "RMS vy (um)"],
            [[s["strip"], s["n_obs"], s["n_rejected"], _num(s["rms_vx_um"], ".1f"),
              _num(s["rms_vy_um"], ".1f")] for s in report["strips"]],
            table_id="strips", numeric=[False, True, True, True, True]))
    if "image_residuals" in images:
        parts.append("<h2>Image residuals over the frame</h2>")
        parts.append(png_img(images["image_residuals"], "image residual vectors per photo"))
    if "image_residual_field" in images:
        parts.append("<h2>Mean image residual field of each camera</h2>")
        parts.append(png_img(images["image_residual_field"],
                             "mean image residual field over the format"))
    return parts


def _exterior(report) -> list[str]:
    """The exterior orientation of every photo with its sigmas and residuals."""
    parts = ["<h2>Exterior orientation</h2>"]
    head = ["photo", "strip", "X (m)", "Y (m)", "Z (m)", "omega (deg)", "phi (deg)",
            "kappa (deg)", "sX (cm)", "sY (cm)", "sZ (cm)", "s omega (deg)", "s phi (deg)",
            "s kappa (deg)", "obs", "RMS vx (um)", "RMS vy (um)"]
    body = [[p["photo"], p["strip"], _num(p["X_m"], ".3f"), _num(p["Y_m"], ".3f"),
             _num(p["Z_m"], ".3f"), _num(p["omega_deg"], ".5f"), _num(p["phi_deg"], ".5f"),
             _num(p["kappa_deg"], ".5f"), *(_num(p[f"s{k}_m"], ".1f", 100) for k in "XYZ"),
             *(_num(p[f"s{k}_deg"], ".5f") for k in ("omega", "phi", "kappa")),
             p.get("n_obs") if p.get("n_obs") is not None else "-",
             _num(p.get("rms_vx_um"), ".1f"), _num(p.get("rms_vy_um"), ".1f")]
            for p in report["photos"]]
    parts.append(html_table(head, body, table_id="photos",
                            numeric=[False, False] + [True] * 15, scroll=len(body) > 25,
                            wide=True))
    return parts


def _warnings(report) -> list[str]:
    """The warnings of the start values and of the adjustment, escaped."""
    adj = report["adjustment"]
    warns = list(adj.get("initial_warnings", ())) + list(adj.get("warnings", ()))
    if warns:
        return ["<h2>Warnings</h2><ul>"
                + "".join(f'<li class="warn">{esc(message_of(w))}</li>' for w in warns) + "</ul>"]
    return []
