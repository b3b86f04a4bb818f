"""The diagnosis's registered rules on hand-made points: the means by position, the paired
reading, the lambda rule and the default's rule."""

import math

import pytest

from studies.kb_absorption.reading import (
    Point,
    by_position_means,
    chosen_lambda,
    paired,
    reading,
    verdict,
)


def point(arm, label, slopes, shares, drop):
    return Point(arm, label, dict(enumerate(slopes)), shares, [1.0] * len(shares), drop, 0.3)


BASE = point("a", "pc", [-0.10, -0.12, -0.08, -0.10], [0.9, 0.7, 0.6, 0.5], 0.40)


def test_the_paired_reading_needs_the_mean_and_three_seeds_of_four():
    flat = point("b", "pc", [-0.02, -0.04, -0.02, -0.11], [0.9, 0.9, 0.9, 0.9], 0.6)
    d, positive, n = paired(flat, BASE)
    assert d == pytest.approx((0.08 + 0.08 + 0.06 - 0.01) / 4) and (positive, n) == (3, 4)
    assert verdict(d, positive, n) == "flattens"
    assert verdict(0.2, 2, 4) == "no change shown"  # a large mean from two seeds
    assert verdict(0.049, 4, 4) == "no change shown"  # every seed, below the threshold
    assert verdict(-0.06, 1, 4) == "steepens"


def test_the_lambda_rule_takes_the_best_later_share_within_the_drop_margin():
    grid = [
        point("c", "l100", [0] * 4, [0.9, 0.95, 0.95, 0.95], 0.55),  # forgets too much
        point("c", "l400", [0] * 4, [0.9, 0.85, 0.80, 0.80], 0.49),
        point("c", "l1600", [0] * 4, [0.9, 0.70, 0.60, 0.60], 0.45),
    ]
    assert chosen_lambda(grid, BASE).label == "l400"
    assert chosen_lambda(grid[:1], BASE).label == "l100"  # none eligible: the lowest drop


def test_the_default_needs_the_bar_at_every_position_and_the_drop_margin():
    text = "\n".join(
        reading({"a": [BASE], "e": [point("e", "g0", [0] * 4, [0.9, 0.8, 0.8, 0.81], 0.5)]})
    )
    assert "(e) g0 qualifies" in text
    text = "\n".join(
        reading({"a": [BASE], "e": [point("e", "g0", [0] * 4, [0.9, 0.8, 0.79, 0.9], 0.5)]})
    )
    assert "no arm qualifies" in text


def test_the_means_by_position_keep_the_seeds_where_the_scores_are_finite():
    """Seed 2's second task ended no evaluation episode (nan): the share at that position is the
    ratio of the other two seeds' means, as the report's table has it, not nan."""
    rows = {
        0: [(0.9, 1.0), (0.4, 0.8)],
        1: [(0.7, 0.8), (0.2, 0.6)],
        2: [(0.5, 0.6), (math.nan, math.nan)],
    }
    shares, active = by_position_means(rows)
    assert shares == pytest.approx([2.1 / 2.4, 0.6 / 1.4])
    assert active == pytest.approx([0.8, 0.7])
    assert math.isnan(by_position_means({0: [(0.5, 0.0)]})[0][0])  # a mean teacher of 0
