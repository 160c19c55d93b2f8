"""joint_errors: the paper's Table 1 and exact small cases."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadrig import joint_errors

DATA = Path(__file__).parent / "data" / "paper_table1.json"


def test_paper_table1_reproduced():
    doc = json.loads(DATA.read_text())
    ideal = {j["joint"]: j["ideal"] for j in doc["joints"]}
    actual = {j["joint"]: j["actual"] for j in doc["joints"]}
    r = joint_errors(actual, ideal)
    expected = [0.036029, 0.037092, 0.026047, 0.031525, 0.024394, 0.025110, 0.039344, 0.026763, 0.025142]
    np.testing.assert_allclose(r.per_joint, expected, atol=5e-7)
    assert r.names == tuple(j["joint"] for j in doc["joints"])
    # The paper's "total error" 0.2714 is the plain sum Σe (its eq. 13 drops the squares).
    assert round(r.total_sum, 4) == 0.2714
    # E = sqrt(Σe²) of these nine errors: 0.0920 (the issue quotes ≈ 0.0911).
    assert r.total_rss == pytest.approx(math.sqrt(sum(e * e for e in expected)), abs=1e-6)
    assert r.total_rss == pytest.approx(0.0911, abs=1e-3)


def test_exact_small_case_arrays():
    r = joint_errors([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert list(r.per_joint) == [5.0, 1.0]
    assert r.total_sum == 6.0
    assert r.total_rss == pytest.approx(math.sqrt(26.0))
    assert "E = rss(e)" in r.table()


def test_dict_uses_ideal_joints_and_reports_missing():
    r = joint_errors({"a": [1, 0, 0], "b": [0, 0, 0], "extra": [9, 9, 9]}, {"a": [0, 0, 0], "b": [0, 0, 0]})
    assert r.names == ("a", "b") and r.total_sum == 1.0
    with pytest.raises(ValueError, match="actual: missing joint"):
        joint_errors({"a": [0, 0, 0]}, {"a": [0, 0, 0], "b": [1, 1, 1]})


@pytest.mark.parametrize(
    "actual, ideal, match",
    [
        ([[0, 0, 0]], [[0, 0]], "ideal: expected"),
        ([[0, 0, 0]], [[0, 0, 0], [1, 1, 1]], "actual: expected shape"),
        ([[np.nan, 0, 0]], [[0, 0, 0]], "finite"),
        (np.zeros((0, 3)), np.zeros((0, 3)), "N ≥ 1"),
    ],
)
def test_bad_inputs(actual, ideal, match):
    with pytest.raises(ValueError, match=match):
        joint_errors(actual, ideal)


def test_dict_ideal_needs_dict_actual():
    with pytest.raises(TypeError, match="actual"):
        joint_errors([[0, 0, 0]], {"a": [0, 0, 0]})
