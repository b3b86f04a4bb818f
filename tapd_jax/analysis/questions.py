"""The questions a report answers first, each a paired difference of two methods' runs on one
metric with its equivalence margin (docs/metrics.md, "The questions"); a report design's
`questions` names its set (`QUESTION_SETS`, analysis/design.py). They were pre-registered where
docs/notebook.md says, before the runs that answer them: a question here changes only with a new
pre-registration.
"""

from __future__ import annotations

import dataclasses

# a question's baseline where it asks of one method's own metric whether it differs from 0 (a
# revisit gain: visit 3 minus visit 1 of the same runs)
ZERO = "0"


@dataclasses.dataclass(frozen=True)
class Question:
    """A comparison the reports answer first: does `method` beat `baseline` on `metric`, paired
    over the seeds they share?"""

    text: str
    method: str  # sweep names (SWEEP_METHODS)
    baseline: str  # or ZERO
    # first_switch: the keeper's retention (difference) at each task's first switch, mean over
    # tasks; first_visit: the normalised first-visit score; transfer: forward transfer; drop and
    # final: the keeper over a sequence (SEQUENCE_QUESTIONS)
    metric: str
    # the equivalence margin, in units of the normalised scale: a difference inside +-margin is
    # too small to matter (docs/metrics.md, "The questions")
    margin: float
    # True where the method answers yes by a lower value (the drop: forgetting less)
    lower_is_better: bool = False
    # the questions Holm's correction goes over together: those of the same family (one family
    # where every question has the default)
    family: str = ""


QUESTIONS = (
    Question(
        "Does P&C keep old tasks better than finetune?",
        "progress-compress",
        "finetune",
        "first_switch",
        0.1,
    ),
    Question(
        "Does Online EWC keep old tasks better than finetune?",
        "online-ewc",
        "finetune",
        "first_switch",
        0.1,
    ),
    Question(
        "Does TAPD's task-agnostic phase raise the first-visit scores?",
        "tapd-v1",
        "progress-compress",
        "first_visit",
        0.1,
    ),
    Question(
        "Does TAPD's task-agnostic phase speed up the first visits?",
        "tapd-v1",
        "progress-compress",
        "transfer",
        0.1,
    ),
)
# a sequence of tasks, one visit each, an order a seed (docs/notebook.md, "Four games in
# sequence", where they were pre-registered): drop, the keeper's loss on each task from the end
# of its training to the end of the sequence; final, its score on every task at the end (mean over
# the tasks: the final ACC)
SEQUENCE_QUESTIONS = (
    Question(
        "Does P&C forget less than finetune over the sequence?",
        "progress-compress",
        "finetune",
        "drop",
        0.1,
        lower_is_better=True,
    ),
    Question(
        "Does Online EWC forget less than finetune over the sequence?",
        "online-ewc",
        "finetune",
        "drop",
        0.1,
        lower_is_better=True,
    ),
    Question(
        "Does P&C end the sequence with a higher ACC than finetune?",
        "progress-compress",
        "finetune",
        "final",
        0.1,
    ),
    Question(
        "Does Online EWC end the sequence with a higher ACC than finetune?",
        "online-ewc",
        "finetune",
        "final",
        0.1,
    ),
    QUESTIONS[2],
    QUESTIONS[3],
)
# the sequence with every task visited three times (issue 42; docs/notebook.md, "Every task
# visited three times", where they were pre-registered). AUCs are the learner's normalised
# first-visit-curve areas per visit (metrics.visit_aucs); cycle_drop_<c>, the keeper's loss on a
# task between its visit in cycle c and that cycle's end. Two families, Holm within each: the
# paper's five, and the drop in each cycle.
REVISIT_QUESTIONS = (
    Question(
        "Does P&C relearn a task faster on its third visit than on its first?",
        "progress-compress",
        ZERO,
        "revisit_gain",
        0.1,
        family="paper",
    ),
    Question(
        "Does TAPD's task-agnostic phase raise the first visits' learning curves?",
        "tapd-v1",
        "progress-compress",
        "visit1_auc",
        0.1,
        family="paper",
    ),
    Question(
        "Does TAPD's task-agnostic phase raise the revisits' learning curves?",
        "tapd-v1",
        "progress-compress",
        "later_visits_auc",
        0.1,
        family="paper",
    ),
    Question(
        "Does P&C end three cycles with a higher ACC than finetune?",
        "progress-compress",
        "finetune",
        "final",
        0.1,
        family="paper",
    ),
    Question(
        "Does Online EWC end three cycles with a higher ACC than finetune?",
        "online-ewc",
        "finetune",
        "final",
        0.1,
        family="paper",
    ),
    *(
        Question(
            f"Does P&C forget less than finetune within cycle {c}?",
            "progress-compress",
            "finetune",
            f"cycle_drop_{c}",
            0.1,
            lower_is_better=True,
            family="cycles",
        )
        for c in (1, 2, 3)
    ),
)
# a design's `questions` -> the questions its reports answer first
QUESTION_SETS = {
    "two-task": QUESTIONS,
    "sequence": SEQUENCE_QUESTIONS,
    "revisits": REVISIT_QUESTIONS,
}
# the sets over a sequence of tasks in a seed's order: their reports add the benchmark's checks,
# the KB's absorption by position, the continual plot and the questions' metrics by game
OVER_A_SEQUENCE = ("sequence", "revisits")
