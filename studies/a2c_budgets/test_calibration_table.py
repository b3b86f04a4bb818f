"""The earlier config's calibration table (calibration.py): window means and the bar, by hand."""

import numpy as np

from studies.a2c_budgets import calibration


def test_calibration_window_means_and_bar(tmp_path):
    """The calibration table: per budget, the mean of the episodes ending in the window before
    it."""
    steps, scores = np.array([10, 40, 60, 100]), np.array([1.0, 3.0, 5.0, 7.0])
    assert calibration.window_mean(steps, scores, 100, 50) == 6.0  # (50, 100]: 60 and 100
    assert calibration.window_mean(steps, scores, 50, 50) == 2.0  # (0, 50]: 10 and 40
    assert np.isnan(calibration.window_mean(steps, scores, 30, 10))
    assert calibration.bar(0.56, 0.65) == 0.56 + 3 * 0.65 and calibration.bar(1.0, 0.1) == 3.0
