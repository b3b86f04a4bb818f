"""The continual-learning metrics of one run, each a formula of docs/metrics.md: scores normalised
against fixed per-game references, first-visit scores, per-switch retention, the average
performance (ACC) after each visit, forgetting, the KB's fidelity to the active column, the
first-visit AUC and forward transfer. A number that cannot be computed is nan."""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict

import numpy as np

from tapd_jax.analysis.design import LEGACY, AnyDesign
from tapd_jax.analysis.runs import Run, phase_starts, random_scores, to_float
from tapd_jax.experiment.methods import method_of, phase_env_steps

CURVE_BINS = 20


@dataclasses.dataclass(frozen=True)
class Normaliser:
    """n(task, s) = (s - random[task]) / (reference[task] - random[task]): 0 is the random
    policy, 1 the from-scratch A2C of the task's budget; nan where either end is missing or the
    reference is no better than random."""

    random: dict[str, float]
    reference: dict[str, float]

    def __call__(self, task: str, score: float) -> float:
        low, high = self.random.get(task), self.reference.get(task)
        if low is None or high is None or high - low <= 1e-9 or not math.isfinite(score):
            return float("nan")
        return (score - low) / (high - low)


def normaliser(
    runs: list[Run], random_json, problems: list[str], design: AnyDesign = LEGACY
) -> Normaliser:
    """The runs' Normaliser (random: `runs.random_scores`; references: the design's), with one
    line in `problems` per game of theirs that cannot be normalised, and why."""
    random = random_scores(runs, random_json, problems)
    norm = Normaliser(random, design.references(runs, problems))
    tasks = list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))
    missing = [t for t in tasks if t not in norm.random]
    if missing:
        problems.append(
            f"no random-policy score for {', '.join(missing)} "
            "(`bin/evaluate --checkpoint RUN --random`): no normalised score there"
        )
    for task in tasks:
        low, high = norm.random.get(task), norm.reference.get(task)
        if low is not None and high is not None and high - low <= 1e-9:
            problems.append(
                f"the reference score of {task} ({high:g}) is no better than random ({low:g}): "
                "no normalised score there"
            )
    return norm


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One end-of-visit evaluation of one network: raw scores on every task it was scored on."""

    after_task: str
    visit: int
    scores: dict[str, float]


def evaluations(run: Run, network: str) -> list[Evaluation]:
    """Every evaluation of `network` (a results.csv network name), in the run's order."""
    out: dict[int, Evaluation] = {}
    for r in run.tables["results"]:
        if r["network"] == network:
            key = int(r["phase_index"])
            out.setdefault(key, Evaluation(r["after_task"], int(r["visit"]), {}))
            out[key].scores[r["eval_task"]] = to_float(r["score"])
    return [out[k] for k in sorted(out)]


def learner_network(run: Run) -> str:
    """The results.csv network that learned the task just visited (its method declares it)."""
    return method_of(run.cfg).learner


def keeper_network(run: Run) -> str:
    """The results.csv network that keeps every task (the KB; Progressive Nets' columns as
    `active` rows; "" for none: plain A2C)."""
    return method_of(run.cfg).keeper


def normalised(evals: list[Evaluation], norm: Normaliser) -> list[dict[str, float]]:
    return [{t: norm(t, s) for t, s in e.scores.items()} for e in evals]


def raw_first_visit(run: Run) -> dict[str, float]:
    """task -> the learner's raw score on the task at the end of its first visit."""
    return {
        e.after_task: e.scores[e.after_task]
        for e in evaluations(run, learner_network(run))
        if e.visit == 0 and e.after_task in e.scores
    }


def first_visit(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(the learner's score on the task at the end of its first visit)."""
    return {t: norm(t, s) for t, s in raw_first_visit(run).items()}


@dataclasses.dataclass(frozen=True)
class Switch:
    """The keeper on `task` before and after a visit to another task (normalised scores)."""

    task: str
    index: int  # 0: the first switch away from the task after its first visit, 1: the next, ...
    visited: str  # the other task visited
    visit: int  # that visit (0-based)
    before: float
    after: float

    @property
    def difference(self) -> float:
        return self.after - self.before


def switches(run: Run, norm: Normaliser) -> list[Switch]:
    """Every switch of the keeper's evaluations: evaluation j after a visit to task B, and each
    task A != B trained before it, with n(A) at evaluation j-1 (before) and at j (after)."""
    keeper = keeper_network(run)
    if not keeper:
        return []
    evals = evaluations(run, keeper)
    scores = normalised(evals, norm)
    trained: list[str] = []
    count: dict[str, int] = defaultdict(int)
    out = []
    for j, e in enumerate(evals):
        for task in trained if j else []:
            if task != e.after_task and task in scores[j] and task in scores[j - 1]:
                before, after = scores[j - 1][task], scores[j][task]
                out.append(Switch(task, count[task], e.after_task, e.visit, before, after))
                count[task] += 1
        trained += [e.after_task] if e.after_task not in trained else []
    return out


def first_switches(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> the difference at the task's first switch, where that switch is the other task's
    first visit (after one visit to each task, every method has had the same steps on the
    earlier tasks; with tasks [A, B]: A after B's first visit)."""
    return {s.task: s.difference for s in switches(run, norm) if s.index == 0 and s.visit == 0}


def acc(run: Run, network: str, norm: Normaliser) -> list[tuple[str, int, float]]:
    """[(after_task, visit, ACC)]: after each visit, the mean of n over the tasks visited so far
    (the last entry: over every task), over those with a score (as `final`: an evaluation that
    finished no episode leaves its task out, not the seed)."""
    out, seen = [], []
    evals = evaluations(run, network)
    for e, n in zip(evals, normalised(evals, norm), strict=True):
        seen += [e.after_task] if e.after_task not in seen else []
        values = [n.get(t, float("nan")) for t in seen]
        out.append((e.after_task, e.visit, mean_finite(values)))
    return out


def forgetting(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> max over the keeper's evaluations from the task's first visit up to the one before
    the last of n(task), minus n(task) at the last; every task but the one visited last."""
    evals = evaluations(run, keeper_network(run)) if keeper_network(run) else []
    if len(evals) < 2:
        return {}
    scores = normalised(evals, norm)
    out = {}
    for task in dict.fromkeys(e.after_task for e in evals):
        if task == evals[-1].after_task:
            continue
        start = next(j for j, e in enumerate(evals) if e.after_task == task)
        earlier = [s[task] for s in scores[start:-1] if math.isfinite(s.get(task, math.nan))]
        if earlier and math.isfinite(scores[-1].get(task, math.nan)):
            out[task] = max(earlier) - scores[-1][task]
    return out


def drop(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(task) at the keeper's evaluation after the task's last visit minus n(task) at the
    last evaluation: what the tasks after it cost it (every task but the one visited last)."""
    evals = evaluations(run, keeper_network(run)) if keeper_network(run) else []
    scores = normalised(evals, norm)
    out = {}
    for task in dict.fromkeys(e.after_task for e in evals):
        trained = max(j for j, e in enumerate(evals) if e.after_task == task)
        if trained < len(evals) - 1:
            out[task] = scores[trained].get(task, math.nan) - scores[-1].get(task, math.nan)
    return out


def final(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(task) at the keeper's last evaluation (their mean: the final ACC)."""
    evals = evaluations(run, keeper_network(run)) if keeper_network(run) else []
    return dict(normalised(evals, norm)[-1]) if evals else {}


def kb_fidelity(run: Run, norm: Normaliser) -> list[tuple[str, int, float, float]]:
    """[(task, visit, n(KB), n(active))] on the task just visited, at each visit's end, for the
    methods whose keeper is a KB distinct from the learner (P&C, TAPD); [] for the others."""
    keeper, learner = keeper_network(run), learner_network(run)
    if not keeper or keeper == learner:
        return []
    active = {(e.after_task, e.visit): e for e in evaluations(run, learner)}
    out = []
    for e in evaluations(run, keeper):
        a = active.get((e.after_task, e.visit))
        if a is not None and e.after_task in e.scores and e.after_task in a.scores:
            t = e.after_task
            out.append((t, e.visit, norm(t, e.scores[t]), norm(t, a.scores[t])))
    return out


def visit_auc(run: Run, task: str, visit: int, bins: int = CURVE_BINS) -> float:
    """Mean over `bins` equal bins of the task's progress phase on `visit` (0-based) of the mean
    raw score of the episodes ending in each bin (empty bins carry the previous one forward; nan
    before the first episode, or where the run has no such visit)."""
    starts = phase_starts(run)
    lengths = phase_env_steps(run.cfg)
    rows = [
        r
        for r in run.tables["episodes"]
        if r["phase"] == "progress" and r["task"] == task and int(r["visit"]) == visit
    ]
    if not rows:
        return float("nan")
    xs = np.array([int(r["env_step"]) - starts[int(r["phase_index"])] for r in rows])
    ys = np.array([to_float(r["score"]) for r in rows])
    length = lengths[int(rows[0]["phase_index"])]  # the phase's env steps, whole rollouts
    # an episode ending at step k*length/bins is in bin k
    curve = bin_means(xs, ys, np.linspace(0, length, bins + 1) + 0.5)
    return float(np.nanmean(curve)) if np.isfinite(curve).any() else float("nan")


def first_visit_auc(run: Run, task: str, bins: int = CURVE_BINS) -> float:
    """`visit_auc` of the task's first visit."""
    return visit_auc(run, task, 0, bins)


def visit_aucs(run: Run, norm: Normaliser) -> dict[str, list[float]]:
    """task -> [n(visit_auc) of each visit of the run's schedule, in order] (the learner's
    relearning curve over visits; nan where a visit logged no episode)."""
    return {
        t: [norm(t, visit_auc(run, t, v)) for v in range(run.cfg.num_visits)]
        for t in dict.fromkeys(run.cfg.tasks)
    }


def visit1_auc(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(AUC of its first visit)."""
    return {t: aucs[0] for t, aucs in visit_aucs(run, norm).items()}


def revisit_gain(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(AUC of its last visit) - n(AUC of its first): > 0 where the method relearns the
    task faster than it first learned it (the tasks of a run of one visit have none)."""
    return {t: aucs[-1] - aucs[0] for t, aucs in visit_aucs(run, norm).items() if len(aucs) > 1}


def later_visits_auc(run: Run, norm: Normaliser) -> dict[str, float]:
    """task -> the mean of n(AUC) over its visits after the first (the paper's revisits)."""
    return {t: mean_finite(aucs[1:]) for t, aucs in visit_aucs(run, norm).items() if len(aucs) > 1}


def cycle_drop(run: Run, norm: Normaliser, cycle: int) -> dict[str, float]:
    """task -> the keeper's n(task) after the task's visit in `cycle` (0-based: one pass over the
    tasks) minus n(task) at the cycle's last evaluation: what the rest of the cycle cost it (every
    task of the cycle but the one visited last in it)."""
    evals = evaluations(run, keeper_network(run)) if keeper_network(run) else []
    scores = normalised(evals, norm)
    mine = [j for j, e in enumerate(evals) if e.visit == cycle]
    if not mine:
        return {}
    end = mine[-1]
    return {
        evals[j].after_task: scores[j].get(evals[j].after_task, math.nan)
        - scores[end].get(evals[j].after_task, math.nan)
        for j in mine
        if j != end
    }


def forward_transfer(run: Run, scratch: Run, norm: Normaliser) -> dict[str, float]:
    """task -> n(first-visit AUC) - n(first-visit AUC of from-scratch A2C at the same seed): 0
    learns as fast as from scratch, > 0 faster (in units of the reference's gain over random)."""
    tasks = dict.fromkeys(run.cfg.tasks)
    return {
        t: norm(t, first_visit_auc(run, t)) - norm(t, first_visit_auc(scratch, t)) for t in tasks
    }


def bin_means(xs: np.ndarray, ys: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean of ys in each grid bin, carried forward over empty bins."""
    out = np.full(len(grid) - 1, np.nan)
    idx = np.digitize(xs, grid) - 1
    for b in range(len(grid) - 1):
        sel = ys[idx == b]
        if sel.size:
            out[b] = sel.mean()
        elif b > 0:
            out[b] = out[b - 1]
    return out


def active_scores(runs: list[Run]) -> dict[str, dict[tuple[int, str], list[float]]]:
    """method label -> (visit, task) -> per-seed raw score of the network that learned the task,
    on it (the active column; Online EWC's and finetune's one network, evaluated as the KB)."""
    out: dict[str, dict[tuple[int, str], list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        learner = learner_network(run)
        for r in run.tables["results"]:
            if r["network"] == learner and r["after_task"] == r["eval_task"]:
                out[run.method][(int(r["visit"]), r["eval_task"])].append(to_float(r["score"]))
    return out


def mean_finite(xs: list[float]) -> float:
    xs = [x for x in xs if not math.isnan(x)]
    return float(np.mean(xs)) if xs else float("nan")


def normalised_means(
    scores: dict[str, dict[tuple[int, str], list[float]]],
    tasks: list[str],
    visits: int,
    norm: Normaliser,
) -> dict[str, np.ndarray]:
    """method -> [visits, tasks] of n(mean raw score over seeds) (`active_scores`' scores)."""
    return {
        m: np.array(
            [
                [norm(t, mean_finite(scores[m].get((v, t), []))) for t in tasks]
                for v in range(visits)
            ]
        )
        for m in scores
    }
