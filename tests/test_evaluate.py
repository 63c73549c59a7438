"""Scoring: paper B's Table 2 follows from its Table 1 by our definitions."""

import numpy as np
import pytest

from irmap.dataset import ScanSet
from irmap.detection import Detection
from irmap.evaluate import format_report, score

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
