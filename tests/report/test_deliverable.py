"""report.html as a deliverable: every table row on paper (the print CSS, parsed; and,
where Chromium and pdftotext are installed, counted in a real PDF), the image-space and
control figures, the w-test table, one unit for the angle sigmas."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.report.html import CSS, PRINT_CSS_MARK

ROOT = Path(__file__).resolve().parents[2]
AREA5 = ROOT / "sample_blocks" / "area5"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def area5_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("r5") / "report"
    res = CliRunner().invoke(cli, ["-q", "block", str(AREA5), "--report", str(out)],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return out


def _blocks(css: str) -> dict[str, list[tuple[str, str]]]:
    """``{"screen": [(selector, body)], "print": [...]}`` of a style sheet with one level
    of ``@media print`` nesting."""
    out = {"screen": [], "print": []}
    i, media = 0, "screen"
    depth_media = None
    depth = 0
    sel_start = 0
    while i < len(css):
        c = css[i]
        if c == "{":
            head = css[sel_start:i].strip()
            if head.startswith("@media print"):
                media, depth_media = "print", depth
                depth += 1
                sel_start = i + 1
            else:
                j = css.index("}", i)
                out[media].append((head, css[i + 1:j]))
                i, sel_start = j, j + 1
        elif c == "}":
            depth -= 1
            if depth_media is not None and depth == depth_media:
                media, depth_media = "screen", None
            sel_start = i + 1
        i += 1
    return out


def _props(body: str) -> dict:
    return {k.strip(): v.strip() for k, v in (p.split(":", 1) for p in body.split(";")
                                              if ":" in p)}


def test_print_css_opens_every_scroll_box_and_breaks_sections():
    assert PRINT_CSS_MARK in CSS
    rules = _blocks(CSS)
    screen = {s: _props(b) for s, b in rules["screen"]}
    printed = {s: _props(b) for s, b in rules["print"]}
    # on screen the long tables scroll; on paper no box may cut a row
    assert screen[".scroll"]["overflow-y"] == "auto"
    scroll_selectors = [s for s, p in screen.items()
                        if any(k.startswith(("overflow", "max-height")) for k in p)]
    for s in scroll_selectors:
        p = printed[s]
        assert p["max-height"].startswith("none") and p["overflow"].startswith("visible"), s
        assert "!important" in p["max-height"] and "!important" in p["overflow"]
    assert printed["section"]["break-before"] == "page"
    assert printed["section.first"]["break-before"] == "auto"
    assert printed["thead"]["display"] == "table-header-group"     # headers repeat
    assert "break-inside" in printed["tr, img"]
    assert printed["img"]["max-width"] == "100%" and printed["img"]["max-height"].endswith("mm")
    assert "A4" in printed["@page"]["size"]


class _Html(HTMLParser):
    """Tables by id with their rows and whether they sit in a scroll box; sections;
    images by alt text."""

    def __init__(self):
        super().__init__()
        self.tables, self.in_scroll, self.images, self.sections = {}, {}, {}, 0
        self._div = []
        self._t = None
        self._row = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "div":
            self._div.append(a.get("class"))
        elif tag == "section":
            self.sections += 1
        elif tag == "table":
            self._t = a.get("id")
            self.tables.setdefault(self._t, [])
            self.in_scroll[self._t] = "scroll" in self._div
        elif tag == "tr" and self._t is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._row.append("")
        elif tag == "img":
            self.images[a["alt"]] = a["src"]

    def handle_endtag(self, tag):
        if tag == "div":
            self._div.pop()
        elif tag == "table":
            self._t = None
        elif tag == "tr" and self._row is not None and self._t is not None:
            self.tables[self._t].append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._row is not None and self._row:
            self._row[-1] += data


def _parse(d):
    p = _Html()
    p.feed((d / "report.html").read_text())
    return p


def test_every_row_is_in_the_html_and_the_long_tables_scroll_on_screen_only(area5_report):
    rep = json.loads((area5_report / "report.json").read_text())
    p = _parse(area5_report)
    assert len(rep["photos"]) == 72
    assert len(p.tables["photos"]) == 1 + 72
    n_check = sum(q["role"] == "check" for q in rep["points"])
    assert n_check == 55 and len(p.tables["check"]) == 1 + 55
    assert p.in_scroll["photos"] and p.in_scroll["check"]      # the print CSS opens them
    assert p.sections >= 6


def test_control_w_test_table_matches_the_json(area5_report):
    rep = json.loads((area5_report / "report.json").read_text())
    tests = rep["control_tests"]
    control = [q for q in rep["points"] if q["role"] in ("control", "horizontal", "vertical")]
    assert {t["point"] for t in tests} == {q["point"] for q in control}
    for t in tests:
        assert set(t) == {"point", "role", "dX_m", "dY_m", "dZ_m", "w_X", "w_Y", "w_Z",
                          "r_X", "r_Y", "r_Z", "suspect", "rejected", "kept"}
        q = next(q for q in control if q["point"] == t["point"])
        for k in "XYZ":
            if t[f"d{k}_m"] is not None:
                assert t[f"d{k}_m"] == pytest.approx(q[f"d{k}_m"], abs=1e-9)
            if t[f"r_{k}"] is not None:
                assert 0.0 <= t[f"r_{k}"] <= 1.0
    rows = _parse(area5_report).tables["control_tests"]
    assert rows[0][:3] == ["point", "role", "dX (cm)"] and len(rows) == 1 + len(tests)
    by = {r[0]: r for r in rows[1:]}
    t = tests[0]
    assert float(by[t["point"]][5]) == pytest.approx(t["w_X"], abs=0.006)


def test_the_new_figures_are_embedded_and_written(area5_report):
    p = _parse(area5_report)
    for name, alt in (("image_residuals", "image residual vectors per photo"),
                      ("image_residual_field", "mean image residual field over the format"),
                      ("control_residuals", "control-point residual arrows"),
                      ("photo_rms", "RMS image residuals per photo")):
        assert (area5_report / f"{name}.png").read_bytes()[:8] == PNG
        assert p.images[alt].startswith("data:image/png;base64,")


def test_the_sigma0_hint_names_a_file_the_report_has(area5_report):
    import aerotri
    from aerotri.diagnostics import message_of

    # area1 (sigma0 1.5, a deformation of each film) gets the hint; its report has the
    # same files as area5's
    run = aerotri.adjust_block(aerotri.read_block(ROOT / "sample_blocks" / "area1"))
    hints = [w for w in run.initial_warnings if w.code.startswith("bundle.sigma0_")]
    names = [n for w in hints for n in re.findall(r"[a-z_]+\.png", message_of(w))]
    assert hints and names and all((area5_report / n).is_file() for n in names)


def test_angle_sigmas_have_one_unit(area5_report):
    rep = json.loads((area5_report / "report.json").read_text())
    assert rep["units"]["angle_sigmas"] == "deg"
    with open(area5_report / "exterior.csv", newline="") as fh:
        ext = list(csv.DictReader(fh))
    rows = _parse(area5_report).tables["photos"]
    head = rows[0]
    assert "s omega (deg)" in head and not any('"' in h or "arcsec" in h for h in head)
    i = head.index("s omega (deg)")
    for r, e, j in zip(rows[1:], ext, rep["photos"]):
        assert float(r[i]) == pytest.approx(float(e["somega_deg"]), abs=6e-6)
        assert float(e["somega_deg"]) == pytest.approx(j["somega_deg"], abs=6e-8)


@pytest.mark.skipif(shutil.which("chromium") is None or shutil.which("pdftotext") is None,
                    reason="chromium or pdftotext not installed")
def test_a_chromium_pdf_holds_every_row(area5_report, tmp_path):
    pdf = tmp_path / "r5.pdf"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                    "--disable-quic", "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}", "--no-pdf-header-footer",
                    f"--print-to-pdf={pdf}", (area5_report / "report.html").as_uri()],
                   capture_output=True, timeout=180, check=False)
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    first = {ln.split()[0] for ln in text.splitlines() if ln.split()}
    rep = json.loads((area5_report / "report.json").read_text())
    photos = [q["photo"] for q in rep["photos"]]
    check = [q["point"] for q in rep["points"] if q["role"] == "check"]
    assert [q for q in photos if q not in first] == []
    assert [q for q in check if q not in first] == []
