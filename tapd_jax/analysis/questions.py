"""The questions a report answers first, each a paired difference of two methods' runs on one
metric with its equivalence margin (docs/metrics.md, "The questions"); a run config's `questions`
names its set (`QUESTION_SETS`). They were pre-registered where docs/notebook.md says, before the
runs that answer them: a question here changes only with a new pre-registration.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Question:
    """A comparison the reports answer first: does `method` beat `baseline` on `metric`, paired
    over the seeds they share?"""

    text: str
    method: str  # sweep names (SWEEP_METHODS)
    baseline: str
    # first_switch: the keeper's retention (difference) at each task's first switch, mean over
    # tasks; first_visit: the normalised first-visit score; transfer: forward transfer; drop and
    # final: the keeper over a sequence (SEQUENCE_QUESTIONS)
    metric: str
    # the equivalence margin, in units of the normalised scale: a difference inside +-margin is
    # too small to matter (docs/metrics.md, "The questions")
    margin: float
    # True where the method answers yes by a lower value (the drop: forgetting less)
    lower_is_better: bool = False


QUESTIONS = (
    Question(
        "Does P&C keep old tasks better than finetune?", "progress-compress", "finetune",
        "first_switch", 0.1,
    ),
    Question(
        "Does Online EWC keep old tasks better than finetune?", "online-ewc", "finetune",
        "first_switch", 0.1,
    ),
    Question(
        "Does TAPD's task-agnostic phase raise the first-visit scores?", "tapd-v1",
        "progress-compress", "first_visit", 0.1,
    ),
    Question(
        "Does TAPD's task-agnostic phase speed up the first visits?", "tapd-v1",
        "progress-compress", "transfer", 0.1,
    ),
)  # fmt: skip
# a sequence of tasks, one visit each, an order a seed (docs/notebook.md, "Four games in
# sequence", where they were pre-registered): drop, the keeper's loss on each task from the end
# of its training to the end of the sequence; final, its score on every task at the end (mean over
# the tasks: the final ACC)
SEQUENCE_QUESTIONS = (
    Question(
        "Does P&C forget less than finetune over the sequence?", "progress-compress",
        "finetune", "drop", 0.1, lower_is_better=True,
    ),
    Question(
        "Does Online EWC forget less than finetune over the sequence?", "online-ewc",
        "finetune", "drop", 0.1, lower_is_better=True,
    ),
    Question(
        "Does P&C end the sequence with a higher ACC than finetune?", "progress-compress",
        "finetune", "final", 0.1,
    ),
    Question(
        "Does Online EWC end the sequence with a higher ACC than finetune?", "online-ewc",
        "finetune", "final", 0.1,
    ),
    QUESTIONS[2],
    QUESTIONS[3],
)  # fmt: skip
# the config's `questions` -> the questions its reports answer first
QUESTION_SETS = {"two-task": QUESTIONS, "sequence": SEQUENCE_QUESTIONS}
