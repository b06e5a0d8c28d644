"""Text layout of the study results beside the paper's own numbers (arc seconds)."""

from __future__ import annotations

import math

from aerotri.report.tables import table

# Table 1 of the method: RMS errors of the elements, arc seconds, for 6, 9, 12, 16 points
PAPER_TABLE1 = {
    "lobanov": {"alpha_l": (28, 22, 10, 0), "alpha_r": (48, 28, 16, 0),
                "omega_r": (40, 10, 6, 0), "kappa_l": (33, 24, 12, 0),
                "kappa_r": (50, 35, 22, 0)},
    "lpi": {"alpha_l": (30, 24, 14, 0), "alpha_r": (48, 22, 14, 0),
            "omega_r": (42, 14, 9, 0), "kappa_l": (30, 20, 14, 0),
            "kappa_r": (46, 30, 20, 0)},
}
PAPER_TABLE3 = {"with weights": {6: (63, 28, 8, 1), 12: (93, 7, 0, 0)},
                "without": {6: (60, 27, 12, 1), 12: (93, 7, 0, 0)}}
ELEMENTS = ("alpha_l", "kappa_l", "alpha_r", "omega_r", "kappa_r")
BIN_LABELS = ('0-30"', '30-60"', '60-90"', '>90"')


def _f(v, nd=0):
    return "-" if v is None or math.isnan(v) else f"{v:.{nd}f}"


def format_table1(t1: dict) -> str:
    rows, rows_true = [], []
    for method, per_n in t1.items():
        for n, r in per_n.items():
            paper = PAPER_TABLE1.get(method, {})
            k = (6, 9, 12, 16).index(n) if n in (6, 9, 12, 16) else None
            rows.append([method, n] + [_f(r["vs_16"].get(e)) for e in ELEMENTS]
                        + ["/".join(str(paper[e][k]) for e in ELEMENTS) if paper and k is not None
                           else "-", r["failed"]])
            rows_true.append([method, n] + [_f(r["vs_truth"].get(e)) for e in ELEMENTS])
    return ("Table 1: RMS errors of the RO elements against the 16-point solution (the paper's "
            "reference), arc seconds\n"
            + table(["method", "points", *ELEMENTS, "paper", "failed"], rows)
            + "\n\nThe same against the true elements (noise-free solution)\n"
            + table(["method", "points", *ELEMENTS], rows_true) + "\n")


def format_table2(t2: dict) -> str:
    rows = []
    for method, per_n in t2.items():
        for n, groups in per_n.items():
            for g, shares in groups.items():
                rows.append([method, n, g] + [_f(s) for s in shares])
    return ("Table 2: share of pairs (%) whose element errors (vs truth) fall in each band\n"
            + table(["method", "points", "elements", *BIN_LABELS], rows) + "\n")


PAPER_WEIGHTS = {"propagated": "with weights", "equal": "without"}


def format_table3(t3: dict) -> str:
    rows = []
    for w, per_n in t3.items():
        for n, r in per_n.items():
            paper = PAPER_TABLE3.get(PAPER_WEIGHTS.get(w, ""), {}).get(n)
            ch = r["max_change"]
            rows.append([w, n] + [_f(s) for s in r["shares"]]
                        + [_f(max(ch.values())) if ch else "-",
                           "/".join(map(str, paper)) if paper else "-"])
    return ("Table 3: distribution (%) of all element errors (vs truth) per weighting; "
            "largest element change against equal weights\n"
            + table(["weights", "points", *BIN_LABELS, 'max change (")', "paper"], rows) + "\n")


def format_iterations(it: dict) -> str:
    rows = [[k, _f(v["mean"], 2), v["max"], v["failed"], f"{v['agree_arcsec']:.2g}"]
            for k, v in it.items() if k != "first_iteration_from_zero"]
    fi = it["first_iteration_from_zero"]
    return ("Iterations to convergence per initial-value strategy\n"
            + table(["init", "mean", "max", "failed", 'max diff vs zero start (")'], rows)
            + f"\nfirst iteration from zero: largest tilt {fi['max_abs_tilt_deg']:.2f} deg "
              f"(true {fi['true_max_abs_tilt_deg']:.2f} deg), kappa error "
              f"{fi['kappa_error_percent']:.1f} % (medians over the pairs)\n")
