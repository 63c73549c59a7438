"""Scoring: paper B's Table 2 follows from its Table 1 by our definitions."""

import numpy as np
import pytest

from irmap.dataset import ScanSet
from irmap.detection import Detection
from irmap.evaluate import combine, format_report, score

TABLE_1 = [[36, 0, 4, 0], [0, 40, 0, 0], [4, 0, 33, 3], [3, 0, 0, 37]]     # paper B, rows true
TYPES = ["plane", "corner", "edge", "cylinder"]


def test_paper_b_table_2_from_table_1():
    truth, found = [], []
    for i, row in enumerate(TABLE_1):
        for j, count in enumerate(row):
            truth += [TYPES[i]] * count
            found += [TYPES[j]] * count
    n = len(truth)
    ds = ScanSet(np.linspace(-1, 1, 5), np.zeros((n, 2, 5)), np.array(truth), np.full(n, 0.3), np.zeros(n),
                 sensor_names=("left", "right"), separation_m=0.11)
    dets = [Detection(f, 0.31, 0.01) for f in found]
    rep = score(dets, ds)
    assert rep["accuracy"] == pytest.approx(146 / 160)
    assert [rep["per_type"][t]["correct_rate"] for t in TYPES] == pytest.approx([0.90, 1.0, 0.825, 0.925])
    assert [rep["per_type"][t]["error_2"] for t in TYPES] == pytest.approx([7 / 43, 0, 4 / 37, 3 / 40])
    assert rep["range_mae_cm"] == pytest.approx(1.0) and rep["azimuth_mae_deg"] == pytest.approx(np.degrees(0.01))
    text = format_report(rep, "paper-b", "rules").splitlines()
    assert text[1].split() == ["P", "36", "-", "4", "-", "40"]          # the paper's layout, its Table 1 row
    overall = next(line for line in text if line.startswith("overall")).split()
    assert overall[1] == "91.2" and overall[2] == "1.00"                # computed here: 146/160, 1 cm


def test_a_report_with_bounds_holds_the_bound_and_the_ratio_per_type_and_pooled():
    n = 8
    kinds = np.array(TYPES * 2)
    ds = ScanSet(np.linspace(-1, 1, 5), np.zeros((n, 1, 5)), kinds, np.full(n, 0.3), np.zeros(n))
    dets = [Detection(k, 0.3 + 0.01 * (i + 1), 0.002) for i, k in enumerate(kinds)]
    bounds = np.column_stack([np.full(n, 0.001), np.full(n, 0.0005)])        # sigma: 1 mm, 0.5 mrad
    rep = score(dets, ds, bounds)
    scale = np.sqrt(2 / np.pi)
    assert rep["range_bound_cm"] == pytest.approx(0.1 * scale)
    assert rep["azimuth_bound_deg"] == pytest.approx(np.degrees(0.0005) * scale)
    plane = rep["per_type"]["plane"]                                          # errors 1 cm and 5 cm
    assert plane["range_ratio"] == pytest.approx(3.0 / (0.1 * scale))
    assert rep["azimuth_ratio"] == pytest.approx(4 / scale)
    both = combine([rep, score(dets, ds, 2 * bounds)])
    assert both["range_bound_cm"] == pytest.approx(0.15 * scale)
    text = format_report(rep, "paper-b-hard", "best")
    assert "r/bound" in text and "bound:  range 0.0798 cm" in text
    with pytest.raises(ValueError, match="bounds of shape"):
        score(dets, ds, bounds[:3])
