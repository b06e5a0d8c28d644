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
