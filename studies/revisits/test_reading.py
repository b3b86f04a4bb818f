"""The revisits' exploratory reading on a hand-made comparison: the final ACC split at the seed's
last-visited task, and the paired differences with finetune."""

import math
from types import SimpleNamespace

from pytest import approx

from studies.revisits.reading import reading, split_final


class FakeComparison:
    """What the reading asks of a Comparison: methods, finished runs, per-task finals."""

    def __init__(self, finals: dict[str, dict[int, dict[str, float]]], orders: dict[int, tuple]):
        self.methods = sorted(finals)
        self._finals, self._orders = finals, orders
        # the seeds every method finished (Comparison.question_seeds)
        self.question_seeds = set.intersection(*(set(f) for f in finals.values()))

    def done(self, method):
        return [
            SimpleNamespace(cfg=SimpleNamespace(seed=s, tasks=self._orders[s]))
            for s in sorted(self._finals[method])
        ]

    def per_task(self, method, metric):
        assert metric == "final"
        return self._finals[method]


ORDERS = {0: ("B", "SI", "Sq", "As"), 1: ("SI", "As", "B", "Sq")}
COMP = FakeComparison(
    {
        "finetune": {
            0: {"B": 0.0, "SI": 0.3, "Sq": 0.0, "As": 6.0},
            1: {"SI": 0.1, "As": 0.2, "B": 0.0, "Sq": 4.0},
        },
        "progress-compress": {
            0: {"B": 0.6, "SI": 0.3, "Sq": math.nan, "As": 0.3},
            1: {"SI": 0.4, "As": 0.2, "B": 0.7, "Sq": 0.3},
        },
    },
    ORDERS,
)


def test_the_final_is_split_at_each_seed_s_own_last_task():
    assert split_final(COMP, "finetune") == {0: approx((0.1, 6.0)), 1: approx((0.1, 4.0))}
    # seed 0's Seaquest has no score: the mean goes over B and SI
    pc = split_final(COMP, "progress-compress")
    assert pc == {0: approx((0.45, 0.3)), 1: approx((1.3 / 3, 0.3))}


def test_the_reading_pairs_each_keeper_with_finetune_by_seed():
    rows = reading(COMP)
    assert rows[2] == "| finetune | 2 | 0.10 | - | 5.00 | - |"
    # P&C's seed 0 has no Seaquest score, but its mean without the last task (Asterix) has B
    # and SI: both seeds count. Means 0.45 and 0.433 (0.442), differences 0.35 and 0.333
    # (0.342); on the last task -5.7 and -3.7 (-4.70); 2 pairs: no 95% interval excludes anything
    assert (
        rows[3] == "| progress-compress | 2 | 0.44 | 0.34 [-inf, inf] | 0.30 | -4.70 [-inf, inf] |"
    )


def test_a_seed_without_a_last_task_score_leaves_the_whole_row():
    comp = FakeComparison(
        {
            # seed 2: finetune alone finished it, so no row counts it (finetune's neither)
            "finetune": {0: {"B": 0.0, "As": 6.0}, 1: {"B": 0.2, "As": 4.0}, 2: {"B": 9, "As": 9}},
            "online-ewc": {0: {"B": 0.5, "As": math.nan}, 1: {"B": 0.6, "As": 0.2}},
        },
        {0: ("B", "As"), 1: ("B", "As"), 2: ("B", "As")},
    )
    # seed 0 has no last-task score: n = 1, both columns over seed 1 alone
    assert reading(comp)[2] == "| finetune | 2 | 0.10 | - | 5.00 | - |"
    assert (
        reading(comp)[3]
        == "| online-ewc | 1 | 0.60 | 0.40 [-inf, inf] | 0.20 | -3.80 [-inf, inf] |"
    )
