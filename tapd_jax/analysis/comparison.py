"""A comparison of methods over seeds: every metric of `metrics` per run, grouped by method label
and seed, with the intervals of `stats`; the questions of the runs' set (their config's
`questions`, `questions.QUESTION_SETS`) answered by paired differences over the seeds two methods
share."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import defaultdict

import numpy as np

from tapd_jax.analysis import metrics, sign_flip, stats
from tapd_jax.analysis.design import LEGACY, AnyDesign
from tapd_jax.analysis.power import holm
from tapd_jax.analysis.questions import QUESTION_SETS, ZERO, Question
from tapd_jax.analysis.runs import Run, is_finished, one_order
from tapd_jax.experiment.methods import method_of

NAN = float("nan")
ALPHA = 0.05  # the questions' two-sided level
NOT_ASKED = "not asked: no seed with a value for both (no normalised score?)"


def base_name(label: str) -> str:
    """A method label's sweep name ("progress-compress (paper-literal)" -> "progress-compress",
    "a2c [lr=0.001]" -> "a2c")."""
    return label.split(" (")[0].split(" [")[0]


@dataclasses.dataclass(frozen=True)
class Answer:
    """One question asked of one pair of method labels."""

    question: Question
    method: str  # the labels compared
    baseline: str
    # mean over shared seeds of (method - baseline), with the inverted sign-flip test's 95%
    # interval (it covers at any n); `bootstrap` is the same mean with the percentile bootstrap
    # interval the earlier pre-registrations named (it under-covers at a few pairs)
    difference: stats.Interval
    bootstrap: stats.Interval
    p: float  # two-sided sign-flip test of the paired differences
    p_equivalence: float  # two one-sided sign-flip tests against +-question.margin
    improvement: stats.Interval  # P(method > baseline), over the per-task values
    # the two methods' means over the seeds, each seed's mean over the tasks finite for both (the
    # one pairing rule: their difference is `difference.point`)
    means: tuple[float, float] = (NAN, NAN)
    p_holm: float = NAN  # p after Holm's correction over the comparison's asked questions
    p_equivalence_holm: float = NAN  # p_equivalence after Holm's correction over them
    asked: int = 1  # how many questions that correction is over

    def _adjusted(self, p: float, p_holm: float) -> tuple[float, str]:
        adjusted = p if math.isnan(p_holm) else p_holm
        holm = f", Holm over {self.asked}: {adjusted:.3g}" if self.asked > 1 else ""
        return adjusted, f"p = {p:.3g}{holm}"

    @property
    def kind(self) -> str:
        """The reading: higher or lower (the two-sided sign-flip test rejects at alpha after Holm),
        else equivalent (both one-sided tests against +-margin reject, after Holm), else
        inconclusive; "not asked" without a pair."""
        if self.difference.n == 0:
            return "not asked"
        p, _ = self._adjusted(self.p, self.p_holm)
        if p < ALPHA:
            return "higher" if self.difference.point > 0 else "lower"
        p_eq, _ = self._adjusted(self.p_equivalence, self.p_equivalence_holm)
        return "equivalent" if p_eq < ALPHA else "inconclusive"

    @property
    def verdict(self) -> str:
        """`kind` with the test that gave it."""
        kind, m = self.kind, self.question.margin
        if kind == "not asked":
            return NOT_ASKED
        _, shown = self._adjusted(self.p, self.p_holm)
        _, shown_eq = self._adjusted(self.p_equivalence, self.p_equivalence_holm)
        if kind in ("higher", "lower"):
            side = "above" if kind == "higher" else "below"
            return f"{kind}: {self.method} {side} {self.baseline} ({shown})"
        if kind == "equivalent":
            return f"equivalent within ±{m:g} (two one-sided tests: {shown_eq})"
        return f"inconclusive ({shown}; against ±{m:g}: {shown_eq}{self._too_few()})"

    def _too_few(self) -> str:
        """ "; n pairs cannot reach p < alpha" where the smallest two-sided p, 2 / 2^n, cannot."""
        n = self.difference.n
        return f"; {n} pairs cannot reach p < {ALPHA}" if 2.0 / 2**n >= ALPHA else ""

    @property
    def registered(self) -> str:
        """The answer as the earlier pre-registrations worded it: the two-sided sign-flip test at
        alpha after Holm, "yes"/"no" where it rejects (yes: the method higher, or lower where the
        question says lower is better), "not resolved" otherwise."""
        d = self.difference
        if d.n == 0:
            return NOT_ASKED
        p, shown = self._adjusted(self.p, self.p_holm)
        if math.isnan(p) or p >= ALPHA:
            return f"not resolved ({shown}{self._too_few()})"
        if self.baseline == ZERO:  # one method's own metric against 0
            yes = d.point < 0 if self.question.lower_is_better else d.point > 0
            side = "above" if d.point > 0 else "below"
            return f"{'yes' if yes else 'no'}: {self.method} {side} 0 ({shown})"
        if self.question.lower_is_better:  # the drop: yes is the method lower
            lower = self.method if d.point < 0 else self.baseline
            return f"{'yes' if d.point < 0 else 'no'}: {lower} lower ({shown})"
        higher = self.method if d.point > 0 else self.baseline
        return f"{'yes' if d.point > 0 else 'no'}: {higher} higher ({shown})"


def primary_interval(differences) -> stats.Interval:
    """The mean of paired differences with the interval a question's answer gives first: the
    inverted sign-flip test's 95% (it covers at any n, docs/metrics.md "Coverage")."""
    return sign_flip.interval(differences)


def read(
    q: Question,
    method: str,
    baseline: str,
    differences: list[float],
    improvement: stats.Interval | None = None,
) -> Answer:
    """The Answer to q from the paired differences (method - baseline, one a seed): both
    intervals, the two-sided sign-flip test and the equivalence test against q.margin (no Holm
    correction yet: `Comparison.answers` adds it)."""
    return Answer(
        q,
        method,
        baseline,
        difference=primary_interval(differences),
        bootstrap=stats.paired_difference(differences, np.zeros(len(differences))),
        p=sign_flip.p_value(differences),
        p_equivalence=sign_flip.equivalence_p(differences, q.margin),
        improvement=improvement or stats.Interval(NAN, NAN, NAN, 0, "not computed"),
    )


def holm_within_families(
    answers: list[Answer | tuple[Question, str]],
) -> list[Answer | tuple[Question, str]]:
    """The answers with Holm's correction over the asked questions of each family (one family
    unless the question set names several), both tests' p-values; the others as they are."""
    corrected = {}
    asked = [a for a in answers if isinstance(a, Answer) and a.difference.n > 0]
    for family in dict.fromkeys(a.question.family for a in asked):
        group = [a for a in asked if a.question.family == family]
        p_holm = holm([a.p for a in group])
        eq_holm = holm([a.p_equivalence for a in group])
        for a, p, eq in zip(group, p_holm, eq_holm, strict=True):
            corrected[id(a)] = dataclasses.replace(
                a, p_holm=p, p_equivalence_holm=eq, asked=len(group)
            )
    return [corrected.get(id(a), a) for a in answers]


# the per-task metrics of one run: name -> (run, normaliser) -> {task: value}; transfer (against
# the seed's from-scratch run) and cycle_drop_<c> are the Comparison's own
PER_RUN = {
    "first_visit": metrics.first_visit,
    "raw_first_visit": lambda run, norm: metrics.raw_first_visit(run),
    "forgetting": metrics.forgetting,
    "first_switch": metrics.first_switches,
    "drop": metrics.drop,
    "final": metrics.final,
    "visit1_auc": metrics.visit1_auc,
    "revisit_gain": metrics.revisit_gain,
    "later_visits_auc": metrics.later_visits_auc,
}


class Comparison:
    """The runs grouped by method label; per-seed values of each metric on finished runs."""

    def __init__(self, runs: list[Run], norm: metrics.Normaliser, design: AnyDesign = LEGACY):
        self.norm = norm
        self.runs = runs
        self._cache: dict[tuple[str, str], dict[int, dict[str, float]]] = {}
        self.tasks = list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))
        self.by_method: dict[str, list[Run]] = defaultdict(list)
        for run in runs:
            self.by_method[run.method].append(run)
        self.methods = sorted(self.by_method)
        self.design = design
        self.question_set = design.question_set(runs)  # its name (QUESTION_SETS)
        self.questions = QUESTION_SETS[self.question_set]
        self.finished = {r.path for r in runs if is_finished(r)}
        self.one_order = one_order(runs)
        # from-scratch A2C by seed: forward transfer's reference at the same seed
        self.scratch = {
            r.cfg.seed: r
            for r in runs
            if method_of(r.cfg).transfer_reference and r.path in self.finished
        }

    def done(self, method: str) -> list[Run]:
        return sorted(
            (r for r in self.by_method[method] if r.path in self.finished), key=lambda r: r.cfg.seed
        )

    def seeds(self, method: str) -> list[int]:
        return [r.cfg.seed for r in self.done(method)]

    # ---- per-run values: {seed: {task: value}} ----
    def per_task(self, method: str, metric: str) -> dict[int, dict[str, float]]:
        """metric: first_visit, raw_first_visit, transfer, forgetting, first_switch, drop, final,
        visit1_auc, revisit_gain, later_visits_auc, cycle_drop_<c> (c = 1, 2, ...: the keeper's
        drop within cycle c) (computed once per method and metric)."""
        if (method, metric) not in self._cache:
            self._cache[(method, metric)] = self._per_task(method, metric)
        return self._cache[(method, metric)]

    def _per_task(self, method: str, metric: str) -> dict[int, dict[str, float]]:
        runs = self.done(method)
        if metric == "transfer":
            return {
                r.cfg.seed: metrics.forward_transfer(r, self.scratch[r.cfg.seed], self.norm)
                if r.cfg.seed in self.scratch
                else {}
                for r in runs
            }
        cycle = metric.removeprefix("cycle_drop_")
        if cycle != metric and cycle.isdigit():  # cycle_drop_1: the first cycle
            return {r.cfg.seed: metrics.cycle_drop(r, self.norm, int(cycle) - 1) for r in runs}
        if metric not in PER_RUN:
            raise ValueError(f"unknown metric {metric!r}")
        return {r.cfg.seed: PER_RUN[metric](r, self.norm) for r in runs}

    def matrix(
        self,
        method: str,
        metric: str,
        tasks: list[str] | None = None,
        seeds: set[int] | None = None,
    ) -> np.ndarray:
        """[seeds, tasks] of a per-task metric (nan where a run has none); `seeds` keeps only
        those."""
        tasks = self.tasks if tasks is None else tasks
        values = self.per_task(method, metric)
        rows = [s for s in sorted(values) if seeds is None or s in seeds]
        return np.array([[values[s].get(t, NAN) for t in tasks] for s in rows], float).reshape(
            len(rows), len(tasks)
        )

    def per_seed(self, method: str, metric: str) -> dict[int, float]:
        """seed -> the mean over tasks of a per-task metric (nan where a run has none), for a
        method alone; compared with another, a seed's mean goes over the tasks both have
        (`paired_means`)."""
        out = {}
        for seed, values in self.per_task(method, metric).items():
            finite = [v for v in values.values() if math.isfinite(v)]
            out[seed] = float(np.mean(finite)) if finite else NAN
        return out

    def switches(self, method: str) -> dict[tuple[str, int], list[tuple[int, metrics.Switch]]]:
        """(task, switch index) -> [(seed, switch)] over the finished runs."""
        out: dict[tuple[str, int], list[tuple[int, metrics.Switch]]] = defaultdict(list)
        for run in self.done(method):
            for s in metrics.switches(run, self.norm):
                out[(s.task, s.index)].append((run.cfg.seed, s))
        return out

    def acc(self, method: str, role: str) -> list[tuple[str, int, list[float]]]:
        """[(after_task, visit, per-seed ACC)] of the keeper or the learner network (`role`), in
        the order of the evaluations (the runs' common prefix)."""
        network = metrics.keeper_network if role == "keeper" else metrics.learner_network
        per_run = [metrics.acc(r, network(r), self.norm) for r in self.done(method) if network(r)]
        width = min((len(a) for a in per_run), default=0)
        return [
            (per_run[0][j][0], per_run[0][j][1], [a[j][2] for a in per_run]) for j in range(width)
        ]

    def fidelity(self, method: str) -> list[tuple[str, int, stats.Interval]]:
        """[(task, visit, ratio of means n(KB) / n(active) over seeds)] at each visit end."""
        rows: dict[tuple[str, int], list[tuple[float, float]]] = defaultdict(list)
        for run in self.done(method):
            for task, visit, kb, active in metrics.kb_fidelity(run, self.norm):
                rows[(task, visit)].append((kb, active))
        return [
            (t, v, stats.ratio_of_means([p[0] for p in pairs], [p[1] for p in pairs]))
            for (t, v), pairs in rows.items()  # in the order of the evaluations
        ]

    # ---- the questions ----
    @functools.cached_property
    def question_seeds(self) -> set[int]:
        """The seeds at which every label the questions compare finished, and from-scratch A2C
        (transfer's reference) where it ran: every question is answered over these, so a
        comparison stopped inside a seed (sweeps go seed-major) leaves that seed out of all of
        them rather than pairing some questions over more seeds than others (computed once: the
        runs are fixed at construction)."""
        asked = {n for q in self.questions for n in (q.method, q.baseline) if n != ZERO}
        involved = {m for m in self.methods if base_name(m) in asked}
        involved |= {r.method for r in self.scratch.values()}
        seeds = [set(self.seeds(m)) for m in involved]
        return set.intersection(*seeds) if seeds else set()

    def answers(self) -> list[Answer | tuple[Question, str]]:
        """Each question for every pair of labels of its two methods, over `question_seeds`: an
        Answer, or (question, why it cannot be asked)."""
        out: list[Answer | tuple[Question, str]] = []
        for q in self.questions:
            mine = [m for m in self.methods if base_name(m) == q.method]
            theirs = (
                [ZERO]
                if q.baseline == ZERO
                else [m for m in self.methods if base_name(m) == q.baseline]
            )
            if not mine or not theirs:
                missing = ", ".join(
                    n for n, ms in ((q.method, mine), (q.baseline, theirs)) if not ms
                )
                out.append((q, f"no {missing} runs in the comparison"))
                continue
            if q.metric == "transfer" and not self.scratch:
                out.append((q, "no finished from-scratch a2c runs (the reference of transfer)"))
                continue
            out += [self.answer(q, m, b) for m in mine for b in theirs]
        return holm_within_families(out)

    def pair_values(self, q: Question, method: str, baseline: str) -> tuple[dict, dict]:
        """{seed: {task: value}} of q's metric for the method and the baseline (ZERO: 0 wherever
        the method has a value, a question of one method's own metric against 0)."""
        x = self.per_task(method, q.metric)
        if baseline == ZERO:
            return x, {seed: dict.fromkeys(tasks, 0.0) for seed, tasks in x.items()}
        return x, self.per_task(baseline, q.metric)

    def shared_tasks(self, q: Question, method: str, baseline: str) -> dict[int, list[str]]:
        """seed -> the tasks finite for both methods on q's metric, for each of `question_seeds`
        where there is one: the tasks every per-seed value of the pair goes over."""
        x, y = self.pair_values(q, method, baseline)
        out = {}
        for seed in sorted(set(x) & set(y) & self.question_seeds):
            shared = [t for t in self.tasks if _finite(x[seed].get(t)) and _finite(y[seed].get(t))]
            if shared:
                out[seed] = shared
        return out

    def differences(self, q: Question, method: str, baseline: str) -> dict[int, float]:
        """seed -> the mean over the tasks finite in both of (method - baseline) on q's metric,
        for each of `question_seeds`."""
        x, y = self.pair_values(q, method, baseline)
        return {
            seed: float(np.mean([x[seed][t] - y[seed][t] for t in shared]))
            for seed, shared in self.shared_tasks(q, method, baseline).items()
        }

    def paired_means(self, q: Question, method: str, baseline: str) -> tuple[float, float]:
        """The method's and the baseline's mean over the seeds of their per-seed means over the
        tasks finite for both: the two numbers whose difference the answer is."""
        x, y = self.pair_values(q, method, baseline)
        shared = self.shared_tasks(q, method, baseline)
        if not shared:
            return NAN, NAN
        return tuple(
            float(np.mean([np.mean([v[s][t] for t in tasks]) for s, tasks in shared.items()]))
            for v in (x, y)
        )

    def answer(self, q: Question, method: str, baseline: str) -> Answer:
        """Per seed of `question_seeds`, the mean over the tasks finite in both of (method -
        baseline); the sign-flip tests and intervals of those; P(method > baseline) over the
        per-task values of those seeds."""
        differences = list(self.differences(q, method, baseline).values())
        mine = self.matrix(method, q.metric, seeds=self.question_seeds)
        theirs = (
            np.zeros_like(mine)
            if baseline == ZERO
            else self.matrix(baseline, q.metric, seeds=self.question_seeds)
        )
        asked = np.isfinite(mine).any(axis=0)  # the tasks the method has a value on
        improvement = stats.probability_of_improvement(mine[:, asked], theirs[:, asked])
        answer = read(q, method, baseline, differences, improvement)
        return dataclasses.replace(answer, means=self.paired_means(q, method, baseline))


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)
