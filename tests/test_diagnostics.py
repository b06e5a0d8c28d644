"""Warnings and refusals as records (aerotri.diagnostics, the codes of aerotri.errors)."""

import json

import pytest

from aerotri.diagnostics import Diagnostic, as_records, codes, note, warning, with_code
from aerotri.errors import AerotriError, BlockFormatError, DegenerateGeometryError


def test_a_diagnostic_is_a_frozen_record_printed_as_its_message():
    d = warning("gnss.weak_correction", "the drift of strip 2 is weakly determined",
                strips=["2"], figures={"sigma_drift_m_per_km": 0.41})
    assert str(d) == "the drift of strip 2 is weakly determined"
    assert d.strips == ("2",) and d.figure("sigma_drift_m_per_km") == 0.41
    assert d.figure("absent") is None
    with pytest.raises(AttributeError):
        d.code = "other"
    # hashable and equal by value: the stages de-duplicate their notes
    assert len({d, warning("gnss.weak_correction", str(d), strips=("2",),
                           figures={"sigma_drift_m_per_km": 0.41})}) == 1


def test_the_json_record_carries_every_field_and_round_trips():
    d = note("start.exterior", "start values from exterior.csv", photos=("a", "b"))
    rec = json.loads(json.dumps(as_records([d])))[0]
    assert rec == {"code": "start.exterior", "severity": "note",
                   "message": "start values from exterior.csv", "photos": ["a", "b"]}


@pytest.mark.parametrize("bad", ["", "two words", " lead"])
def test_a_code_is_one_word(bad):
    with pytest.raises(ValueError, match="one word"):
        Diagnostic(bad, "text")


def test_severity_is_checked():
    with pytest.raises(ValueError, match="severity"):
        Diagnostic("x.y", "text", severity="fatal")


def test_selection_by_code_prefix():
    ws = [warning("gnss.weak_correction", "a"), warning("gnss", "b"),
          warning("gnssx.other", "c"), "plain text"]
    assert [str(d) for d in with_code(ws, "gnss")] == ["a", "b"]
    assert codes(ws) == ("gnss.weak_correction", "gnss", "gnssx.other", "unclassified")


def test_errors_carry_codes_and_become_refusal_records():
    assert AerotriError("x").code == "error"
    assert BlockFormatError("bad", "f.csv", 2, "X").code == "format.invalid"
    e = DegenerateGeometryError("collinear control", code="datum.collinear_control",
                                points=("1", "2"), figures={"spread_m": 0.01})
    d = e.diagnostic()
    assert (d.code, d.severity, d.points) == ("datum.collinear_control", "refusal", ("1", "2"))
    assert d.message == "collinear control" and d.figure("spread_m") == 0.01
    assert isinstance(e, ValueError)


def _used_codes():
    """Every code aerotri/ gives a warning, note, failure or refusal: the first argument of
    ``warning(``/``note(``/``failure(``, ``code="..."``, the ``code`` class attributes of
    the errors, the
    plausibility checks' codes, and dotted literals of a stage of those outside ``io/``
    (a code held in a variable: ``adjust.control_plan_sigma_optimistic``; io/ names
    block.toml keys such as ``gnss.imu_convention``)."""
    import re
    from pathlib import Path

    from aerotri.plausibility import Check

    code = r"[a-z][a-z0-9_]*(?:\.[a-z0-9_]+)+"
    pats = [re.compile(rf'\b(?:warning|note|failure)\(\s*"({code})"'),
            re.compile(rf'\bcode="({code})"'),
            re.compile(r'^\s+code = "([a-z0-9_.]+)"', re.M)]
    files = {"csv", "toml", "json", "png", "html", "md", "txt", "py", "asc", "tif", "gpkg"}
    out, literals = {c.code for c in Check} | {"unclassified"}, set()
    for p in sorted((Path(__file__).parents[1] / "aerotri").rglob("*.py")):
        text = p.read_text()
        for pat in pats:
            out |= set(pat.findall(text))
        if "io" not in p.parts:
            literals |= {m for m in re.findall(rf'"({code})"', text)
                         if m.rsplit(".", 1)[1] not in files}
    stages = {c.split(".")[0] for c in out}
    return out | {m for m in literals if m.split(".")[0] in stages}


def test_every_code_is_documented_in_outputs_md():
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "outputs.md").read_text()
    table = text[text.index("## Warnings, notes and refusals"):]
    documented = set()
    for row in table.splitlines():
        if row.startswith("| `"):
            documented |= set(re.findall(r"`([a-z0-9_.]+)`", row.split(" | ")[0]))
    used = _used_codes()
    assert len(used) > 90
    assert not sorted(used - documented), "codes missing in docs/outputs.md"
    assert not sorted(documented - used), "docs/outputs.md lists codes aerotri does not use"


def test_typed_start_and_attachment_keep_their_text():
    from aerotri.chaining.block import Attachment, StripAttachment
    from aerotri.chaining.grow import Placement, StartFrom

    assert str(Placement(StartFrom.RESECTION, 7)) == "resection (7 points)"
    assert str(Placement(StartFrom.PIECE)) == "piece"
    assert str(StripAttachment(Attachment.TIES, ("1", "3"))) == "ties to 1, 3"
    gone = StripAttachment(Attachment.LEFT_OUT, reason="strip 2: no models")
    assert gone.left_out and str(gone) == "left out: strip 2: no models"
    assert not StripAttachment(Attachment.CONTROL).left_out
