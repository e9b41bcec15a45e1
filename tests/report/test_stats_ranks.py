"""The one signed-rank computation: rank sums against a hand count, and inside wilcoxon."""

import numpy as np
import pytest

from robocal.report import signed_rank_sums, wilcoxon


def test_signed_rank_sums_by_hand():
    a = [1.0, 2.0, 3.0, 4.0, 5.0]
    b = [1.5, 1.0, 3.0, 6.0, 1.0]
    # d = a - b = -0.5, 1, 0 (dropped), -2, 4 -> |d| ranks 1, 2, 3, 4: r+ = 2 + 4, r- = 1 + 3
    assert signed_rank_sums(a, b) == (6.0, 4.0)
    assert signed_rank_sums(a, a) == (0.0, 0.0)
    w = wilcoxon(a, b)
    assert (w["r_plus"], w["r_minus"]) == (6.0, 4.0)
    assert w["statistic"] == pytest.approx(min(6.0, 4.0))  # scipy's two-sided statistic is the smaller sum
    with pytest.raises(Exception, match="mismatched lengths"):
        signed_rank_sums([1.0, 2.0], [1.0])
