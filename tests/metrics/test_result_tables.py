from __future__ import annotations

import numpy as np
import pytest

from cov2pose.metrics import ADD_S, AUC_ADD_S, AUC_ADDS, object_scores, per_object_table, render_markdown


def test_object_scores_from_errors():
    add_err = np.array([1.0, 5.0, 20.0, 200.0])  # mm; diameter 100 -> threshold 10 mm
    adi_err = np.array([0.5, 2.0, 8.0, 150.0])
    plain = object_scores(add_err, adi_err, diameter=100.0, symmetric=False)
    sym = object_scores(add_err, adi_err, diameter=100.0, symmetric=True)
    assert plain[ADD_S] == pytest.approx(50.0) and sym[ADD_S] == pytest.approx(75.0)
    assert sym[AUC_ADDS] == sym[AUC_ADD_S] == plain[AUC_ADDS]
    assert plain[AUC_ADD_S] < plain[AUC_ADDS]
    # AUC in metres: 200 mm (0.2 m) is beyond 10 cm, the others count
    assert 0 < plain[AUC_ADD_S] < 75.0


def test_per_object_table_uses_paper_order_names_and_mean():
    scores = {12: {ADD_S: 70.0}, 1: {ADD_S: 60.0}, 10: {ADD_S: 50.0}}
    rows = per_object_table(scores, "lmo")
    assert [r["name"] for r in rows] == ["ape", "eggbox", "holepuncher", "Avg."]
    assert [r["symmetric"] for r in rows] == [False, True, False, False]
    assert rows[-1][ADD_S] == pytest.approx(60.0) and rows[-1]["obj_id"] is None
    md = render_markdown(rows, transpose=True)
    assert md.splitlines()[0] == "| Metric | ape | eggbox* | holepuncher | Avg. |"
    assert "| ADD(-S) | 60.0 | 50.0 | 70.0 | 60.0 |" in md


def test_ycbv_table_has_three_columns_and_unknown_datasets_fall_back():
    scores = {i: {ADD_S: float(i), AUC_ADDS: 90.0, AUC_ADD_S: 80.0} for i in (13, 2)}
    rows = per_object_table(scores, "ycbv")
    assert [r["name"] for r in rows] == ["003_cracker_box", "024_bowl", "Avg."]
    md = render_markdown(rows)
    assert md.splitlines()[0] == "| Object | ADD(-S) | AUC of ADD-S | AUC of ADD(-S) |"
    assert "| 024_bowl* | 13.0 | 90.0 | 80.0 |" in md and "| Avg. | 7.5 | 90.0 | 80.0 |" in md
    rows = per_object_table({3: {"x": 1.0}}, None)
    assert rows[0]["name"] == "obj_000003"
    with pytest.raises(ValueError, match="missing metric"):
        per_object_table({1: {"x": 1.0}}, "lm")
