"""The reports' 95% intervals, by hand: a mean's t interval and a success rate's Wilson interval."""

import math

import numpy as np
import pytest

from objnav_train.evaluate import binned_interval
from objnav_train.intervals import mean_ci, unit_mean_ci, wilson


def test_confidence_interval_by_hand():
    m, lo, hi = mean_ci([0.1, 0.2, 0.3])  # sd 0.1, t(0.975, df=2) = 4.302653
    half = 4.302653 * 0.1 / math.sqrt(3)
    assert m == pytest.approx(0.2) and lo == pytest.approx(0.2 - half) and hi == pytest.approx(0.2 + half)
    m, lo, hi = mean_ci([0.5])
    assert m == 0.5 and math.isnan(lo) and math.isnan(hi)  # one seed: no interval
    assert mean_ci([0.3, 0.3, 0.3])[1:] == (pytest.approx(0.3), pytest.approx(0.3))
    # a rate's or an SPL's bounds within [0, 1]: mean_ci's are -1.10..1.77 here
    assert mean_ci([0.0, 0.0, 1.0])[1] < 0 < 1 < mean_ci([0.0, 0.0, 1.0])[2]
    assert unit_mean_ci([0.0, 0.0, 1.0]) == (pytest.approx(1 / 3), 0.0, 1.0)
    assert all(math.isnan(b) for b in unit_mean_ci([0.5])[1:])


def test_wilson_interval_by_hand():
    # z = 1.959964: 0 of 4 -> [0, z^2/4 / (1 + z^2/4)] = [0, 0.4899]; 5 of 10 -> 0.5 -+ 0.2634
    assert wilson(0, 4) == (0.0, pytest.approx(0.48990, abs=1e-5))
    assert wilson(4, 4) == (pytest.approx(0.51010, abs=1e-5), pytest.approx(1.0))
    assert wilson(5, 10) == (pytest.approx(0.23659, abs=1e-5), pytest.approx(0.76341, abs=1e-5))
    assert all(math.isnan(b) for b in wilson(0, 0))


def test_a_distance_bins_interval_keeps_its_width_at_none_of_n():
    """Eval's success-against-distance figure: a bin where no episode succeeded still has an interval
    (the normal approximation's was a point), an SPL bin of one episode has none, and SPL's stays
    within [0, 1]."""
    assert binned_interval(np.zeros(4), "success") == (0.0, 0.0, pytest.approx(0.48990, abs=1e-5))
    assert binned_interval(np.array([0.7]), "spl") == (0.7, 0.7, 0.7)
    m, low, high = binned_interval(np.array([0.0, 0.0, 0.9]), "spl")
    assert m == pytest.approx(0.3) and low == 0.0 and 0.3 < high <= 1.0
