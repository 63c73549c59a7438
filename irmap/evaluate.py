"""Scoring detections against ground truth, in the papers' layout, beside the papers' figures."""

from __future__ import annotations

import math

import numpy as np

from irmap_robot.geometry import difference
from .dataset import ScanSet
from .detection import TARGET_TYPES, UNDECIDED, Detection

__all__ = ["score", "combine", "format_report", "PAPER_FIGURES", "SHORT"]

SHORT = {"plane": "P", "corner": "C", "edge": "E", "cylinder": "CY", UNDECIDED: "U"}

# What the papers report. Paper A: Tables 1-4 (IROS 2002); paper B: Tables 1-2.
PAPER_FIGURES = {
    ("paper-a", "ls-maxdip"): {"accuracy": 0.93, "range_mae_cm": 1.2, "azimuth_mae_deg": 3.5,
                               "correct": [29 / 30, 30 / 30, 26 / 30, 26 / 30],
                               "range_cm": [1.0, 0.7, 1.1, 1.8], "azimuth_deg": [4.1, 5.7, 2.3, 1.7]},
    ("paper-a", "ls-cog"): {"accuracy": 0.89, "range_mae_cm": 1.7, "azimuth_mae_deg": 2.8,
                            "correct": [30 / 30, 30 / 30, 23 / 30, 24 / 30],
                            "range_cm": [0.5, 0.7, 4.3, 1.5], "azimuth_deg": [2.9, 2.8, 3.0, 2.4]},
    ("paper-a", "matched"): {"accuracy": 0.97, "range_mae_cm": 0.8, "azimuth_mae_deg": 1.6,
                             "correct": [30 / 30, 30 / 30, 29 / 30, 27 / 30],
                             "range_cm": [0.7, 0.7, 0.8, 1.0], "azimuth_deg": [1.2, 1.7, 1.8, 1.8]},
    ("paper-b", "rules"): {"accuracy": 0.913, "range_mae_cm": 0.55, "azimuth_mae_deg": 1.03,
                           "correct": [0.90, 1.00, 0.825, 0.925],
                           "error_1": [0.10, 0.0, 0.175, 0.075], "error_2": [0.163, 0.0, 0.108, 0.075]},
}


def score(detections: list[Detection], truth: ScanSet, bounds: np.ndarray | None = None) -> dict:
    """Confusion matrix and errors of ``detections`` against ``truth`` (one per scan).

    Range and azimuth errors are absolute, over every scan of a true type (the papers' Table 4
    averages them so), undecided scans left out of the means. ``bounds (n, 2)``, when given:
    each scan's Cramer-Rao standard deviations of range (m) and azimuth (rad)
    (:meth:`irmap.protocol.Lab.bounds`); the report then holds, over the same scans as the
    errors, the mean absolute error an efficient estimator would reach, sqrt(2 / pi) sigma
    (``range_bound_cm``, ``azimuth_bound_deg``), and the ratios error / bound.
    """
    from .limits import BOUND_SCALE

    if len(detections) != truth.n_scans:
        raise ValueError(f"{len(detections)} detections for {truth.n_scans} scans")
    cols = list(TARGET_TYPES) + [UNDECIDED]
    m = np.zeros((4, 5), dtype=int)
    r_err = [[] for _ in range(4)]
    a_err = [[] for _ in range(4)]
    r_bnd = [[] for _ in range(4)]
    a_bnd = [[] for _ in range(4)]
    if bounds is not None and np.shape(bounds) != (truth.n_scans, 2):
        raise ValueError(f"bounds of shape {np.shape(bounds)} for {truth.n_scans} scans (expected ({truth.n_scans}, 2))")
    for k, (d, t, r, a) in enumerate(zip(detections, truth.truth_type, truth.truth_range_m, truth.truth_azimuth_rad)):
        if t not in TARGET_TYPES:
            continue
        i = TARGET_TYPES.index(t)
        m[i, cols.index(d.type if d.type in cols else UNDECIDED)] += 1
        if math.isfinite(d.range_m) and math.isfinite(r):
            r_err[i].append(abs(d.range_m - r) * 100)
            if bounds is not None:
                r_bnd[i].append(BOUND_SCALE * bounds[k, 0] * 100)
        if math.isfinite(d.azimuth_rad) and math.isfinite(a):
            a_err[i].append(math.degrees(abs(difference(d.azimuth_rad, a))))
            if bounds is not None:
                a_bnd[i].append(math.degrees(BOUND_SCALE * bounds[k, 1]))
    return _summary(m, r_err, a_err, r_bnd if bounds is not None else None, a_bnd if bounds is not None else None)


def _mean(x) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def _summary(m, r_err, a_err, r_bnd=None, a_bnd=None) -> dict:
    n_true = m.sum(axis=1)
    n_found = m[:, :4].sum(axis=0)
    correct = np.diag(m[:, :4])
    per_type = {}
    for i, t in enumerate(TARGET_TYPES):
        per_type[t] = {
            "n": int(n_true[i]),
            "correct_rate": float(correct[i] / n_true[i]) if n_true[i] else math.nan,
            "error_1": float(1 - correct[i] / n_true[i]) if n_true[i] else math.nan,
            "error_2": float((n_found[i] - correct[i]) / n_found[i]) if n_found[i] else 0.0,
            "range_mae_cm": float(np.mean(r_err[i])) if r_err[i] else math.nan,
            "azimuth_mae_deg": float(np.mean(a_err[i])) if a_err[i] else math.nan,
        }
        if r_bnd is not None:
            per_type[t] |= _bound_keys(r_err[i], a_err[i], r_bnd[i], a_bnd[i])
    all_r = [x for e in r_err for x in e]
    all_a = [x for e in a_err for x in e]
    extra = {}
    if r_bnd is not None:
        extra = _bound_keys(all_r, all_a, [x for e in r_bnd for x in e], [x for e in a_bnd for x in e])
        extra["_bounds"] = (r_bnd, a_bnd)
    return extra | {
        "n": int(m.sum()),
        "accuracy": float(correct.sum() / max(m.sum(), 1)),
        "confusion": {"labels": list(TARGET_TYPES), "columns": list(TARGET_TYPES) + [UNDECIDED],
                      "matrix": m.tolist()},
        "range_mae_cm": float(np.mean(all_r)) if all_r else math.nan,
        "azimuth_mae_deg": float(np.mean(all_a)) if all_a else math.nan,
        "per_type": per_type,
        "_errors": (r_err, a_err),
    }


def _bound_keys(r_err, a_err, r_bnd, a_bnd) -> dict:
    rb, ab = _mean(r_bnd), _mean(a_bnd)
    return {"range_bound_cm": rb, "azimuth_bound_deg": ab,
            "range_ratio": _mean(r_err) / rb if rb > 0 else math.nan,
            "azimuth_ratio": _mean(a_err) / ab if ab > 0 else math.nan}


def combine(reports: list[dict]) -> dict:
    """Several runs (seeds) as one: confusion matrices summed, errors (and bounds) pooled."""
    m = sum(np.array(r["confusion"]["matrix"]) for r in reports)
    r_err = [[x for r in reports for x in r["_errors"][0][i]] for i in range(4)]
    a_err = [[x for r in reports for x in r["_errors"][1][i]] for i in range(4)]
    if all("_bounds" in r for r in reports):
        r_bnd = [[x for r in reports for x in r["_bounds"][0][i]] for i in range(4)]
        a_bnd = [[x for r in reports for x in r["_bounds"][1][i]] for i in range(4)]
        return _summary(m, r_err, a_err, r_bnd, a_bnd)
    return _summary(m, r_err, a_err)


def public(report: dict) -> dict:
    """The report without its private error lists, NaN as None (for JSON)."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    return clean({k: v for k, v in report.items() if not k.startswith("_")})


def format_report(report: dict, protocol: str, method: str, title: str = "") -> str:
    """The papers' layout: confusion (rows true, columns found, totals), rates, errors I and II,
    range and azimuth errors per type, each beside the paper's figure where it gives one."""
    paper = PAPER_FIGURES.get((protocol, method))
    m = np.array(report["confusion"]["matrix"])
    show_u = m[:, 4].sum() > 0
    cols = ["P", "C", "E", "CY"] + (["U"] if show_u else [])
    mm = m if show_u else m[:, :4]
    lines = [title] if title else []
    lines.append("target" + "".join(f"{c:>7}" for c in cols) + f"{'total':>8}")
    for i, t in enumerate(TARGET_TYPES):
        lines.append(f"{SHORT[t]:<6}" + "".join(f"{(v if v else '-'):>7}" for v in mm[i]) + f"{mm[i].sum():>8}")
    lines.append(f"{'total':<6}" + "".join(f"{v:>7}" for v in mm.sum(axis=0)) + f"{mm.sum():>8}")
    lines.append("")
    bounded = "range_bound_cm" in report
    head = f"{'type':<8}{'correct %':>10}{'err I %':>9}{'err II %':>10}{'range cm':>10}{'azim deg':>10}"
    if bounded:
        head += f"{'r/bound':>9}{'a/bound':>9}"
    if paper:
        head += "   | paper:" + (f"{'correct %':>10}" if "correct" in paper else "") + \
                (f"{'range cm':>9}{'azim deg':>9}" if "range_cm" in paper else "") + \
                (f"{'err I %':>9}{'err II %':>9}" if "error_1" in paper else "")
    lines.append(head)
    for i, t in enumerate(TARGET_TYPES):
        p = report["per_type"][t]
        row = (f"{SHORT[t]:<8}{100 * p['correct_rate']:>10.1f}{100 * p['error_1']:>9.1f}{100 * p['error_2']:>10.1f}"
               f"{p['range_mae_cm']:>10.2f}{p['azimuth_mae_deg']:>10.2f}")
        if bounded:
            row += f"{p['range_ratio']:>9.1f}{p['azimuth_ratio']:>9.1f}"
        if paper:
            row += "   |       "
            if "correct" in paper:
                row += f"{100 * paper['correct'][i]:>10.1f}"
            if "range_cm" in paper:
                row += f"{paper['range_cm'][i]:>9.1f}{paper['azimuth_deg'][i]:>9.1f}"
            if "error_1" in paper:
                row += f"{100 * paper['error_1'][i]:>9.1f}{100 * paper['error_2'][i]:>9.1f}"
        lines.append(row)
    lines.append(f"{'overall':<8}{100 * report['accuracy']:>10.1f}{'':>19}"
                 f"{report['range_mae_cm']:>10.2f}{report['azimuth_mae_deg']:>10.2f}"
                 + (f"{report['range_ratio']:>9.1f}{report['azimuth_ratio']:>9.1f}" if bounded else ""))
    if bounded:
        lines.append(f"bound:  range {report['range_bound_cm']:.4f} cm, azimuth {report['azimuth_bound_deg']:.4f} deg "
                     f"(Cramer-Rao, as a mean absolute error; r/bound, a/bound: error / bound)")
    if paper:
        lines.append(f"paper:  {100 * paper['accuracy']:.1f} % correct, range {paper['range_mae_cm']:.2f} cm, "
                     f"azimuth {paper['azimuth_mae_deg']:.2f} deg")
    return "\n".join(lines)
