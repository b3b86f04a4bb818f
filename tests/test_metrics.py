"""The continual-learning metrics (docs/metrics.md) on made-up runs, against hand-computed values,
and the comparison's questions answered from them."""

import json
import math
import shutil

import numpy as np
import pytest
import yaml
from helpers import FINETUNE, NORM, PC, RANDOM, REFERENCE, A, B, make_run

from tapd_jax.analysis import comparison, metrics, questions
from tapd_jax.analysis.comparison import Comparison
from tapd_jax.analysis.design import LEGACY
from tapd_jax.analysis.power import holm
from tapd_jax.analysis.runs import config_mismatches, load_run
from tapd_jax.analysis.sweep_report import questions_table
from tapd_jax.experiment import methods


def _rounded(rows):
    return [tuple(round(x, 9) if isinstance(x, float) else x for x in row) for row in rows]


def test_normalised_against_fixed_references():
    assert NORM(A, 3.0) == 0.5 and NORM(B, 10.0) == 1.0 and NORM(A, 1.0) == 0.0
    assert math.isnan(NORM("MinAtar/Asterix", 3.0))  # no reference
    assert math.isnan(metrics.Normaliser({A: 2.0}, {A: 2.0})(A, 3.0))  # reference at random


def test_first_visit_switches_acc_forgetting_and_fidelity_by_hand(tmp_path):
    run = load_run(make_run(tmp_path, "pc", "progress-compress", 0, PC), [])
    assert metrics.first_visit(run, NORM) == {A: 1.0, B: 1.0}
    assert metrics.raw_first_visit(run) == {A: 5.0, B: 10.0}
    # the KB on A: 1.0 -> 0.5 after B v1, 1.0 -> 0.75 after B v2; on B: 0.8 -> 0.6 after A v2
    got = [
        (s.task, s.index, s.visited, s.visit, s.before, s.after)
        for s in metrics.switches(run, NORM)
    ]
    assert _rounded(got) == (
        [
            (A, 0, B, 0, 1.0, 0.5),
            (B, 0, A, 1, 0.8, 0.6),
            (A, 1, B, 1, 1.0, 0.75),
        ]
    )
    # at the first switch after one visit to each task: A's only (B's first comes after A v2)
    assert metrics.first_switches(run, NORM) == pytest.approx({A: -0.5})
    # ACC over the tasks visited so far: [1], [(0.5 + 0.8) / 2], [(1 + 0.6) / 2], [(0.75 + 0.9) / 2]
    assert [x for _, _, x in metrics.acc(run, "kb", NORM)] == pytest.approx([1, 0.65, 0.8, 0.825])
    assert [x for _, _, x in metrics.acc(run, "active", NORM)] == pytest.approx(
        [1, 0.5, 0.625, 0.5]
    )
    # forgetting of A, the only task before the last one visited: max(1, 0.5, 1) - 0.75
    assert metrics.forgetting(run, NORM) == pytest.approx({A: 0.25})
    assert _rounded(metrics.kb_fidelity(run, NORM)) == (
        [(A, 0, 1.0, 1.0), (B, 0, 0.8, 1.0), (A, 1, 1.0, 1.25), (B, 1, 0.9, 1.0)]
    )


def test_a_run_ending_on_a_task_still_shows_its_forgetting_per_switch(tmp_path):
    """Forgetting leaves out the last task (it cannot show any), per-switch retention does not."""
    run = load_run(make_run(tmp_path, "ft", "finetune", 0, FINETUNE), [])
    assert metrics.forgetting(run, NORM) == pytest.approx({A: 1.0 - 0.25})
    assert B not in metrics.forgetting(run, NORM)
    assert _rounded(
        [(s.task, s.difference) for s in metrics.switches(run, NORM) if s.task == B]
    ) == ([(B, round(0.2 - 1.0, 9))])
    assert metrics.kb_fidelity(run, NORM) == []  # its keeper is its learner


def test_auc_and_forward_transfer_paired_by_seed(tmp_path):
    episodes = [(0, 10, A, 1.0), (0, 50, A, 3.0), (0, 100, A, 5.0)]
    run = load_run(make_run(tmp_path, "pc", "progress-compress", 0, PC, episodes), [])
    scratch_episodes = [(0, 10, A, 1.0), (0, 60, A, 1.0)]
    scratch = load_run(make_run(tmp_path, "a2c", "a2c", 0, {}, scratch_episodes), [])
    # 10 bins of 10 env steps: 1 | carried 1 1 1 | 3 at step 50 | carried 3 3 3 3 | 5 at step 100
    assert metrics.first_visit_auc(run, A, bins=10) == pytest.approx((1 * 4 + 3 * 5 + 5) / 10)
    auc = metrics.first_visit_auc(run, A)  # 20 bins of 5 steps; bin 0 holds no episode (nan)
    assert auc == pytest.approx((1 * 8 + 3 * 10 + 5) / 19)
    transfer = metrics.forward_transfer(run, scratch, NORM)
    assert transfer[A] == pytest.approx((auc - 1) / 4 - 0.0)  # scratch stays at random
    assert math.isnan(transfer[B])  # no episodes of B


def test_the_questions_are_paired_differences_over_shared_seeds(tmp_path):
    runs = []
    for seed, shift in enumerate((0.0, 0.4, -0.4, 0.2, -0.2, 0.1)):
        # P&C keeps A at 3 + shift after B (n 0.5 + shift / 4), finetune at 1 + shift (n 0 + ...)
        pc = {k: [dict(e) for e in v] for k, v in PC.items()}
        pc["kb"][1][A] = 3 + shift
        ft = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        ft["kb"][1][A] = 1 + shift
        runs.append(make_run(tmp_path, f"pc_s{seed}", "progress-compress", seed, pc))
        runs.append(make_run(tmp_path, f"ft_s{seed}", "finetune", seed, ft))
    runs.append(make_run(tmp_path, "ft_s9", "finetune", 9, FINETUNE))  # an unpaired seed
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    answers = {a.question.text: a for a in comp.answers() if not isinstance(a, tuple)}
    a = answers[questions.QUESTIONS[0].text]
    # per seed: P&C -0.5 - ... : the same shift in both, so every paired difference is 0.5
    assert (a.method, a.baseline) == ("progress-compress", "finetune")
    assert a.difference.n == 6 and a.difference.point == pytest.approx(0.5)
    assert a.difference.low == pytest.approx(0.5) and a.difference.high == pytest.approx(0.5)
    # all 6 differences positive: only the all-plus and all-minus of 64 sign patterns reach it
    assert a.p == pytest.approx(2 / 64)
    assert a.registered == "yes: progress-compress higher (p = 0.0312)"
    assert a.verdict == "higher: progress-compress above finetune (p = 0.0312)"
    assert a.improvement.point == pytest.approx(1.0)  # every P&C run above every finetune run
    # a drop question answers yes by a lower value: six negative differences, P&C forgets less
    forgets = comparison.read(
        questions.SEQUENCE_QUESTIONS[0], "progress-compress", "finetune", [-0.5] * 6
    )
    assert forgets.registered == "yes: progress-compress lower (p = 0.0312)"
    missing = [x for x in comp.answers() if isinstance(x, tuple)]
    assert {q.metric for q, _ in missing} >= {"first_visit", "transfer"}  # no tapd, no a2c runs


def test_a_sequence_config_asks_for_the_drop_and_the_final_acc_by_hand(tmp_path):
    """drop: n(task) after the task's last visit minus at the end (the task visited last has
    none); final: n at the end. P&C's KB: A 1.0 after its second visit, 0.75 at the end; finetune
    1.0 and 0.25. A config of the sequence set asks its six questions, the two-task set's four."""
    pc = load_run(make_run(tmp_path, "pc", "progress-compress", 0, PC), [])
    ft = load_run(make_run(tmp_path, "ft", "finetune", 0, FINETUNE), [])
    assert metrics.drop(pc, NORM) == {A: pytest.approx(0.25)}
    assert metrics.final(pc, NORM) == {A: pytest.approx(0.75), B: pytest.approx(0.9)}
    assert metrics.drop(ft, NORM) == {A: pytest.approx(0.75)}
    runs = []
    for seed in range(3):
        for name, method, scores in (("pc", "progress-compress", PC), ("ft", "finetune", FINETUNE)):
            runs.append(
                make_run(
                    tmp_path / "seq", f"{name}_s{seed}", method, seed, scores, questions="sequence"
                )
            )
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    assert comp.questions == questions.SEQUENCE_QUESTIONS and len(comp.questions) == 6
    answers = {a.question.text: a for a in comp.answers() if not isinstance(a, tuple)}
    forgets = answers["Does P&C forget less than finetune over the sequence?"]
    assert forgets.difference.n == 3 and forgets.difference.point == pytest.approx(0.25 - 0.75)
    acc = answers["Does P&C end the sequence with a higher ACC than finetune?"]
    assert acc.difference.point == pytest.approx((0.75 + 0.9) / 2 - (0.25 + 0.9) / 2)
    assert len(Comparison([pc, ft], NORM).questions) == 4  # the default: two-task
    with pytest.raises(ValueError, match="different question sets"):
        Comparison([pc, load_run(runs[0], [])], NORM)


NAN = float("nan")
# two seeds over [A, B] in two orders, one visit each (the sequence's question set)
SEQUENCE_RUNS = {
    ("ft", 0): ("finetune", [A, B], {"kb": [{A: 5, B: 0}, {A: 1, B: 10}]}),
    ("ft", 1): ("finetune", [B, A], {"kb": [{A: 1, B: 10}, {A: 5, B: NAN}]}),
    ("pc", 0): (
        "progress-compress",
        [A, B],
        {"kb": [{A: 4, B: 0}, {A: 3, B: 8}], "active": [{A: 5, B: 1}, {A: 1, B: 10}]},
    ),
    ("pc", 1): (
        "progress-compress",
        [B, A],
        {"kb": [{A: 1, B: 6}, {A: 4, B: 6}], "active": [{A: 1, B: 10}, {A: 5, B: 2}]},
    ),
}


def _sequence_comparison(tmp_path) -> Comparison:
    paths = [
        make_run(
            tmp_path,
            f"{name}_s{seed}",
            method,
            seed,
            scores,
            tasks=tasks,
            num_visits=1,
            questions="sequence",
        )
        for (name, seed), (method, tasks, scores) in SEQUENCE_RUNS.items()
    ]
    return Comparison([load_run(p, []) for p in paths], NORM)


def test_the_sequence_checks_of_the_benchmark_by_hand(tmp_path):
    """Seed 0 visits A then B, seed 1 B then A. finetune's drop: seed 0 n_A 1.0 -> 0.0 (1.0), seed
    1 B's last score nan (no finished episode): no drop that seed, one value missing of two and
    one of the keeper's eight scores. P&C's KB at its first compress: n_A 0.75 of the column's
    1.0 (seed 0), n_B 0.6 of 1.0 (seed 1): ratio of means 0.675, under the 0.9 bar."""
    from tapd_jax.analysis import sequence_checks as checks

    comp = _sequence_comparison(tmp_path)
    drop = checks.baseline_drop(comp)
    assert drop.n == 1 and drop.point == pytest.approx(1.0)
    fidelity = checks.first_compress_fidelity(comp, "progress-compress")
    assert fidelity.n == 2 and fidelity.point == pytest.approx(0.675)
    assert checks.missing(comp, "finetune", "drop") == (1, 2)
    assert checks.missing(comp, "finetune", "final") == (1, 4)
    assert checks.missing_evaluations(comp, "finetune") == (1, 8)
    assert checks.missing_evaluations(comp, "progress-compress") == (0, 8)
    # ACC over the tasks with a score, as the final ACC: seed 1 ends at n_A(5) = 1.0, not nan
    assert metrics.acc(comp.done("finetune")[1], "kb", NORM)[-1][2] == pytest.approx(1.0)
    # one pairing rule: P&C's drop against finetune's over the tasks both have a value for, seed
    # 0's A alone (P&C 0.25, finetune 1.0); seed 1 has none (finetune's B is nan). Each method's
    # own tasks would give P&C 0.125 (its seed 1 drop 0 too) against 1.0, not the answer's -0.75
    text = "Does P&C forget less than finetune over the sequence?"
    answers = [a for a in comp.answers() if not isinstance(a, tuple)]
    (forgets,) = [a for a in answers if a.question.text == text]
    assert forgets.means == (pytest.approx(0.25), pytest.approx(1.0))
    assert forgets.difference.point == pytest.approx(-0.75) and forgets.difference.n == 1
    md = "\n".join(checks.section(comp))
    assert "| 0.675 [" in md and "| >= 0.9 | no |" in md
    assert "| finetune | drop | 1 / 2 |" in md and "| progress-compress | drop | 0 / 2 |" in md


def test_the_kbs_absorption_by_position_by_hand(tmp_path):
    """P&C at seed 0 visits A then B: n(KB) / n(active) 0.75 / 1.0 at position 1 (A), 0.8 / 1.0
    at 2 (B): slope +0.05; seed 1, B then A: 0.6 / 1.0, then 0.75 / 1.0: slope +0.15. By position
    the ratios of means 0.675 and 0.775; the slopes' mean 0.10, negative at no seed. Finetune has
    no KB: no table."""
    from tapd_jax.analysis import absorption

    comp = _sequence_comparison(tmp_path)
    got = absorption.by_position(comp, "progress-compress")
    assert got == {
        0: [pytest.approx((0.75, 1.0)), pytest.approx((0.8, 1.0))],
        1: [pytest.approx((0.6, 1.0)), pytest.approx((0.75, 1.0))],
    }
    assert absorption.seed_slopes(comp, "progress-compress") == {
        0: pytest.approx(0.05),
        1: pytest.approx(0.15),
    }
    assert absorption.by_position(comp, "finetune") == {}
    assert absorption.slope([0.9, float("nan"), 0.5]) == pytest.approx(-0.2)  # over the finite
    md = "\n".join(absorption.section(comp))
    assert "| 1 | 0.68 [" in md and "| 0.675 [" in md and "| 0.775 [" in md
    assert "0.100 [" in md and "negative at 0 of 2 seeds" in md and "**finetune**" not in md


def test_the_revisit_metrics_over_three_cycles_by_hand(tmp_path):
    """P&C over [A, B], three visits each. One episode early in each progress phase, so each
    visit's AUC is that episode's score: A 3, 4, 5 (n 0.5, 0.75, 1.0), B 2, 2, 8 (n 0.2, 0.2, 0.8):
    revisit gain (last - first visit) A 0.5, B 0.6; visits 2-3 A 0.875, B 0.5. The KB on A after A's
    visit and at its cycle's end (B's evaluation): 5 -> 3, 5 -> 4, 5 -> 1: cycle drops 0.5, 0.25,
    1.0 (B, last in every cycle, has none)."""
    from tapd_jax.analysis.runs import phase_starts

    kb = [{A: 5, B: 0}, {A: 3, B: 10}, {A: 5, B: 6}, {A: 4, B: 9}, {A: 5, B: 5}, {A: 1, B: 10}]
    active = [{A: 5, B: 10}] * 6
    path = make_run(
        tmp_path, "pc", "progress-compress", 0, {"kb": kb, "active": active}, num_visits=3
    )
    run = load_run(path, [])
    starts = phase_starts(run)
    progress = [(i, p) for i, p in enumerate(methods.schedule(run.cfg)) if p.kind == "progress"]
    auc = {A: [3, 4, 5], B: [2, 2, 8]}
    episodes = [(i, starts[i] + 10, p.task, auc[p.task][p.visit]) for i, p in progress]
    run = load_run(
        make_run(
            tmp_path / "with",
            "pc",
            "progress-compress",
            0,
            {"kb": kb, "active": active},
            episodes,
            num_visits=3,
        ),
        [],
    )
    assert metrics.visit_aucs(run, NORM) == {
        A: pytest.approx([0.5, 0.75, 1.0]),
        B: pytest.approx([0.2, 0.2, 0.8]),
    }
    assert metrics.revisit_gain(run, NORM) == {A: pytest.approx(0.5), B: pytest.approx(0.6)}
    assert metrics.later_visits_auc(run, NORM) == {A: pytest.approx(0.875), B: pytest.approx(0.5)}
    assert metrics.first_visit_auc(run, A) == 3.0  # the first visit's, as before
    for cycle, expected in enumerate([0.5, 0.25, 1.0]):
        assert metrics.cycle_drop(run, NORM, cycle) == {A: pytest.approx(expected)}
    assert metrics.cycle_drop(run, NORM, 3) == {}  # no fourth cycle
    comp = Comparison([run], NORM)
    assert comp.per_task("progress-compress", "cycle_drop_2") == {0: {A: pytest.approx(0.25)}}
    assert comp.per_task("progress-compress", "visit1_auc")[0] == {
        A: pytest.approx(0.5),
        B: pytest.approx(0.2),
    }


def test_reference_scores_and_config_mismatches_are_reported(tmp_path):
    one = load_run(make_run(tmp_path, "a", "finetune", 0, FINETUNE), [])
    other = load_run(
        make_run(
            tmp_path,
            "b",
            "finetune",
            1,
            FINETUNE,
            reference_scores={A: 6.0, B: 10.0},
            num_env_steps_progress=200,
        ),
        [],
    )
    problems = []
    assert LEGACY.references([one, other], problems) == REFERENCE
    assert len(problems) == 1 and "different reference scores for MinAtar/Breakout" in problems[0]
    lines = config_mismatches([one, other], {"seed", "method"})
    assert [ln.split("`")[1] for ln in lines] == ["num_env_steps_progress"]
    assert config_mismatches([one, other], {"num_env_steps_progress"}) == []
    none = load_run(make_run(tmp_path, "c", "finetune", 2, FINETUNE, reference_scores={}), [])
    problems = []
    assert LEGACY.references([none], problems) == {}
    assert "no reference score for MinAtar/Breakout, MinAtar/SpaceInvaders" in problems[0]


def _sweep(tmp_path, seeds=(0, 1, 2)):
    """A sweep of P&C, finetune and a2c at `seeds`, P&C keeping A better by 0.5 at every seed."""
    sweep = tmp_path / "sweep"
    (sweep / "runs").mkdir(parents=True)
    points = []
    for seed in seeds:
        shift = 0.4 * (seed % 3 - 1)
        pc = {k: [dict(e) for e in v] for k, v in PC.items()}
        pc["kb"][1][A] = 3 + shift
        ft = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        ft["kb"][1][A] = 1 + shift
        episodes = [(0, 10, A, 1.0 + shift), (0, 60, A, 3.0)]
        make_run(sweep / "runs", f"pc_s{seed}", "progress-compress", seed, pc, episodes)
        make_run(sweep / "runs", f"ft_s{seed}", "finetune", seed, ft, episodes)
        make_run(sweep / "runs", f"a2c_s{seed}", "a2c", seed, {"active": PC["active"]}, episodes)
        points += [
            {"name": f"{m}_s{seed}", "overrides": {"method": m, "seed": seed}}
            for m in ("progress-compress", "finetune", "a2c")
        ]
    (sweep / "sweep.json").write_text(json.dumps({"points": points}))
    random = tmp_path / "random.json"
    random.write_text(json.dumps({"results": [{"game": t, "mean": v} for t, v in RANDOM.items()]}))
    return sweep, random


def test_the_sweep_report_answers_first(tmp_path):
    from tapd_jax.analysis.sweep_report import build_sweep_report

    sweep, random = _sweep(tmp_path)
    md = build_sweep_report(sweep, random).read_text()
    sections = [ln for ln in md.splitlines() if ln.startswith("## ")]
    assert sections[0] == "## The questions"
    row = next(ln for ln in md.splitlines() if ln.startswith("| Does P&C keep"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    # 3 pairs: the sign-flip interval is everything (no value can be rejected at 95%)
    assert cells[1:3] == ["first_switch", "3"]
    assert cells[4:6] == ["0.50 [-inf, inf]", "[0.50, 0.50]"]
    # the two means whose difference the row is (each seed's over the tasks both have)
    mine, theirs = (float(x) for x in cells[3].split(" / "))
    assert mine - theirs == pytest.approx(0.50, abs=0.011)
    assert cells[6] == "1.00 [1.00, 1.00]"
    assert cells[7] == "not resolved (p = 0.25; 3 pairs cannot reach p < 0.05)"
    assert cells[8] == (
        "inconclusive (p = 0.25; against ±0.1: p = 1; 3 pairs cannot reach p < 0.05)"
    )
    assert "not asked: no online-ewc runs" in md
    # per-switch retention of A after B v1: P&C 0.5 - 1 + shift/4 over shifts -0.4, 0, 0.4
    assert "| progress-compress | Breakout | 1: after SpaceInvaders v1 | -0.50 [" in md
    assert "| 3 |" in md and "10,000 resamples, seed 0" in md
    for png in ("retention.png", "retention_matrix.png", "differences.png", "improvement.png"):
        assert (sweep / "report" / png).exists(), png
    assert "## Missing or damaged inputs" not in md
    # the same CSVs, the same digits (the bootstrap is seeded)
    again = build_sweep_report(sweep, random, out=tmp_path / "again").read_text()
    assert again == md


def test_over_a_sequence_in_an_order_a_seed_the_report_plots_by_position(tmp_path):
    """Seed 0 visits A then B, seed 1 B then A (one visit each): row k of `positions` is the task
    visited k-th, whichever game it is; the sweep report of sequence runs draws the continual
    plot and the matrix by position (and a two-task sweep's report does not)."""
    from tapd_jax.analysis import comparison_figures as cf
    from tapd_jax.analysis.sweep_report import build_sweep_report

    sweep = tmp_path / "sweep"
    orders = {
        0: ([A, B], [{A: 5, B: 0}, {A: 3, B: 10}]),
        1: ([B, A], [{A: 1, B: 10}, {A: 5, B: 5}]),
    }
    points = []
    for seed, (tasks, kb) in orders.items():
        make_run(
            sweep / "runs",
            f"ft_s{seed}",
            "finetune",
            seed,
            {"kb": kb},
            tasks=tasks,
            num_visits=1,
            questions="sequence",
        )
        overrides = {"method": "finetune", "seed": seed, "tasks": tasks}  # as --orders latin
        points.append({"name": f"ft_s{seed}", "overrides": overrides})
    (sweep / "sweep.json").write_text(json.dumps({"points": points}))
    runs = [load_run(sweep / "runs" / f"ft_s{s}", []) for s in orders]
    comp = Comparison(runs, NORM)
    # n_A(s) = (s - 1) / 4, n_B(s) = s / 10: the first task 1.0 then 0.5, the second 0.0 then 1.0
    expected = [[[1.0, 0.5], [0.0, 1.0]], [[1.0, 0.5], [0.0, 1.0]]]
    assert cf.positions(comp, "finetune").tolist() == expected
    assert metrics.drop(runs[1], NORM) == {B: pytest.approx(0.5)}  # B, first at seed 1
    md = build_sweep_report(sweep, None).read_text()
    assert "## Scores across the sequence" in md and "the task visited k-th" in md
    assert "finetune (2 runs, 2 finished)" in md  # an order a seed is not an arm of the sweep
    assert (sweep / "report" / "sequence.png").exists() and "## Checks of the benchmark" in md
    assert "| method | after visit 1 | after visit 2 | n |" in md  # ACC: no game heads a column
    assert "| finetune | Breakout | 1: away | -0.45 |" in md  # a switch, not seed 0's next game
    by_game = md.split("### Drop and final score by game")[1].split("**final**")
    # the games' own random scores here: n_A(5) = 1, n_A(3) = 0.55, n_B(10) = 1, n_B(5) = 0.30;
    # a game's drop only at the seed it comes first (A at seed 0, B at seed 1), its final at both
    assert "| finetune | 0.45 | 0.70 | 2 |" in by_game[0]
    assert "| finetune | 0.77 [0.55, 1.00] | 0.65 [0.30, 1.00] | 2 |" in by_game[1]
    runs_md = (sweep / "report" / "report.md").read_text()  # no run's order numbers the games
    assert f"| | {A} | {B} |" in runs_md and "Task 1:" not in runs_md
    two_task, _ = _sweep(tmp_path / "two")
    two_md = build_sweep_report(two_task, None).read_text()
    assert "## Scores across the sequence" not in two_md and "## Checks of" not in two_md


def test_a_revisits_sweep_gets_the_sequences_sections_by_cycle(tmp_path):
    """Two seeds in two orders, three visits each, the revisits design in the sweep: the report
    has the benchmark's checks (finetune's drop within the first cycle), the KB's absorption by
    position, the continual plot over all six evaluations and the drops by cycle by game. By hand
    (NORM): finetune's first task after its visit and at its cycle's end, seed 0 (A) 1.0 -> 0.0,
    1.0 -> 0.5, 1.0 -> 0.0; seed 1 (B) 1.0 -> 0.5 in every cycle."""
    from tapd_jax.analysis import comparison_figures as cf
    from tapd_jax.analysis import sequence_checks as checks
    from tapd_jax.analysis.design import FILE, load
    from tapd_jax.analysis.sweep_report import build_sweep_report

    sweep = tmp_path / "sweep"
    cycle = {0: [{A: 5, B: 0}, {A: 1, B: 10}], 1: [{A: 1, B: 10}, {A: 5, B: 5}]}
    middle = {0: [{A: 5, B: 0}, {A: 3, B: 10}], 1: cycle[1]}
    points = []
    for seed, tasks in ((0, [A, B]), (1, [B, A])):
        keeper = cycle[seed] + middle[seed] + cycle[seed]
        for name, method, scores in (
            ("ft", "finetune", {"kb": keeper}),
            ("pc", "progress-compress", {"kb": keeper, "active": [{A: 5, B: 10}] * 6}),
        ):
            make_run(
                sweep / "runs", f"{name}_s{seed}", method, seed, scores, tasks=tasks, num_visits=3
            )
            overrides = {"method": method, "seed": seed, "tasks": tasks}
            points.append({"name": f"{name}_s{seed}", "overrides": overrides})
    # P&C at seed 0 logs one episode early in each progress phase: its AUC is that score, A 3, 4,
    # 5 and B 2, 2, 8 over the visits
    from tapd_jax.analysis.runs import phase_starts

    pc0 = load_run(sweep / "runs" / "pc_s0", [])
    starts = phase_starts(pc0)
    auc = {A: [3, 4, 5], B: [2, 2, 8]}
    progress = [(i, p) for i, p in enumerate(methods.schedule(pc0.cfg)) if p.kind == "progress"]
    episodes = [(i, starts[i] + 10, p.task, auc[p.task][p.visit]) for i, p in progress]
    shutil.rmtree(pc0.path)
    scores = {"kb": cycle[0] + middle[0] + cycle[0], "active": [{A: 5, B: 10}] * 6}
    make_run(
        sweep / "runs",
        "pc_s0",
        "progress-compress",
        0,
        scores,
        episodes,
        tasks=[A, B],
        num_visits=3,
    )
    (sweep / "sweep.json").write_text(json.dumps({"points": points}))
    (sweep / FILE).write_text(f"questions: revisits\nreference_scores: {{{A}: 5, {B}: 10}}\n")
    runs = [load_run(sweep / "runs" / p["name"], []) for p in points]
    comp = Comparison(runs, NORM, load(sweep / FILE))
    assert comp.question_set == "revisits" and checks.drop_metric(comp) == "cycle_drop_1"
    drop = checks.baseline_drop(comp)
    assert drop.n == 2 and drop.point == pytest.approx((1.0 + 0.5) / 2)
    assert comp.per_seed("finetune", "cycle_drop_2") == {0: pytest.approx(0.5), 1: 0.5}
    assert cf.positions(comp, "finetune").shape == (2, 2, 6)  # seeds, tasks, evaluations
    md = build_sweep_report(sweep, None).read_text()
    assert "| finetune forgets: its drop within the first cycle, mean over seeds" in md
    assert "## The KB's absorption by position" in md and "**progress-compress**" in md
    by_game = md.split("### Drop by cycle and final score by game")[1]
    assert [ln for ln in by_game.splitlines() if ln.startswith("**")] == [
        "**cycle_drop_1**",
        "**cycle_drop_2**",
        "**cycle_drop_3**",
        "**final**",
    ]
    assert (sweep / "report" / "sequence.png").exists() and "after visit 6" in md
    # the AUC by visit (seed 1 logged no episode: seed 0's alone), read as its directions: A
    # rises at each visit, B stays then rises; finetune logged none
    table = md.split("### Learning-curve area by visit")[1].split("\n\n")[2].splitlines()
    assert table[0].startswith("| method | Breakout v1 | Breakout v2 | Breakout v3 | SpaceInv")
    row = next(r for r in table if r.startswith("| progress-compress |")).split(" | ")[1:-1]
    assert [c[-1] for c in row[1:3]] == ["↑", "↑"] and [c[-1] for c in row[4:6]] == ["=", "↑"]
    # report.md's Table 3 analogue in normalised units too: the active column at its reference
    # on every visit (1.00, level against the visit before)
    runs_md = (sweep / "report" / "report.md").read_text()
    normalised = runs_md.split("## Active column on each task after each visit, normalised")[1]
    pc_rows = [r for r in normalised.splitlines() if r.startswith("| *progress-compress* |")]
    assert [r.count("1.00 ± 0.00") for r in pc_rows] == [2, 2, 2]
    assert [r.count(" =") for r in pc_rows] == [0, 2, 2]
    assert "|".join(next(r for r in table if r.startswith("| finetune |")).split("|")[2:8]) == (
        " - | - | - | - | - | - "
    )


def test_a_sweep_report_borrows_a_baseline_from_another_sweep(tmp_path):
    from tapd_jax.analysis.sweep_report import build_sweep_report
    from tapd_jax.commands.report import main as report_main

    other, random = _sweep(tmp_path)  # P&C, finetune, a2c at seeds 0-2
    method = {"pc": "progress-compress", "ft": "finetune", "a2c": "a2c"}
    points = [
        {"name": d.name, "method": method[d.name.split("_")[0]], "overrides": {"seed": 0}}
        for d in sorted((other / "runs").iterdir())
    ]
    mine = tmp_path / "mine"
    (mine / "runs").mkdir(parents=True)
    for p in points:
        if p["method"] == "progress-compress":  # P&C moves to a sweep of its own
            shutil.move(other / "runs" / p["name"], mine / "runs" / p["name"])
    (other / "sweep.json").write_text(json.dumps({"points": points}))
    (mine / "sweep.json").write_text(
        json.dumps({"points": [p for p in points if p["method"] == "progress-compress"]})
    )
    alone = build_sweep_report(mine, random).read_text()
    assert "not asked: no finetune runs in the comparison" in alone
    md = build_sweep_report(mine, random, borrowed=[(other, "finetune")]).read_text()
    assert f"Borrowed from other sweeps: finetune: 3 runs of `{other}`." in md
    row = next(ln for ln in md.splitlines() if ln.startswith("| Does P&C keep"))
    cells = [c.strip() for c in row.split("|")[2:6]]
    assert cells[:2] == ["first_switch", "3"] and cells[3] == "0.50 [-inf, inf]"
    assert "a2c" not in row and "online-ewc runs" in md  # only the borrowed method joins
    assert report_main([str(mine), "--with", f"{other}:nope"]) == 2  # no run of that method
    assert report_main([str(mine), "--with", "no-colon"]) == 2


def test_a_sweep_without_a_kb_says_so_under_kb_fidelity(tmp_path):
    from tapd_jax.analysis.sweep_report import build_sweep_report

    sweep, random = _sweep(tmp_path)
    for seed in (0, 1, 2):
        shutil.rmtree(sweep / "runs" / f"pc_s{seed}")
    md = build_sweep_report(sweep, random).read_text()
    section = md.split("### KB fidelity")[1].split("###")[0].strip().splitlines()
    assert section == ["(no method here has a KB)"]


def test_bad_inputs_are_one_line_each_and_the_rest_is_reported(tmp_path):
    from tapd_jax.analysis.sweep_report import build_sweep_report

    sweep, random = _sweep(tmp_path, seeds=(0, 1))
    # a truncated CSV; a run whose config differs beyond the axes; a method with one seed
    with (sweep / "runs" / "pc_s1" / "results.csv").open("a") as f:
        f.write("0,3,MinAtar/Breakout")
    config = yaml.safe_load((sweep / "runs" / "ft_s1" / "config.yaml").read_text())
    (sweep / "runs" / "ft_s1" / "config.yaml").write_text(
        yaml.safe_dump({**config, "entropy_coef": 0.05})
    )
    make_run(sweep / "runs", "ewc_s0", "online-ewc", 0, FINETUNE)
    md = build_sweep_report(sweep, random).read_text()
    problems = md.split("## Missing or damaged inputs")[1].strip().splitlines()
    assert any("pc_s1/results.csv`: 1 truncated or malformed row(s) skipped" in p for p in problems)
    assert any("config key `entropy_coef`" in p for p in problems)
    assert any(p.startswith("- online-ewc: 1 finished run(s), fewer than 2") for p in problems)
    assert "## The questions" in md and "| Does Online EWC" in md


def test_a_sweep_axis_makes_arms_and_a_repeated_run_is_left_out(tmp_path):
    from tapd_jax.analysis.sweep_report import labelled_by_axes

    runs = [
        load_run(make_run(tmp_path, f"pc_{c}_s{s}", "progress-compress", s, PC, entropy_coef=c), [])
        for c in (0.01, 0.02)
        for s in (0, 1)
    ]
    again = load_run(make_run(tmp_path / "x", "pc_0.01_s0", "progress-compress", 0, PC), [])
    problems = []
    arms = labelled_by_axes([*runs, again], {"method", "seed", "entropy_coef"}, problems)
    assert sorted((r.method, r.cfg.seed) for r in arms) == [
        ("progress-compress [entropy_coef=0.01]", 0),
        ("progress-compress [entropy_coef=0.01]", 1),
        ("progress-compress [entropy_coef=0.02]", 0),
        ("progress-compress [entropy_coef=0.02]", 1),
    ]
    assert len(problems) == 1
    assert "a second run of progress-compress [entropy_coef=0.01] at seed 0" in problems[0]
    # a value one method has alone (--set online-ewc:ewc_lambda=20) makes no arm
    ewc = [
        load_run(
            make_run(tmp_path / "e", f"ewc_s{s}", "online-ewc", s, FINETUNE, ewc_lambda=20.0), []
        )
        for s in (0, 1)
    ]
    labels = {r.method for r in labelled_by_axes([*runs[:2], *ewc], {"ewc_lambda"}, [])}
    assert labels == {"progress-compress", "online-ewc"}


def test_the_verdicts_are_holm_corrected_over_the_questions_asked(tmp_path):
    runs = []
    for seed, shift in enumerate((0.0, 0.4, -0.4, 0.2, -0.2, 0.1)):
        kept = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        kept["kb"][1][A] = 3 + shift  # keeps A at n 0.5 + shift / 4 after B
        ft = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        ft["kb"][1][A] = 1 + shift
        for method, scores in (("progress-compress", kept), ("online-ewc", kept), ("finetune", ft)):
            runs.append(make_run(tmp_path, f"{method}_s{seed}", method, seed, scores))
    answers = [
        a
        for a in Comparison([load_run(p, []) for p in runs], NORM).answers()
        if not isinstance(a, tuple)
    ]
    assert [a.method for a in answers] == ["progress-compress", "online-ewc"]
    # each alone p = 2/64 < 0.05; Holm over two: 2 x 2/64 for the smaller, the larger no lower
    for a in answers:
        assert a.p == pytest.approx(2 / 64) and a.p_holm == pytest.approx(4 / 64)
        assert a.registered == "not resolved (p = 0.0312, Holm over 2: 0.0625)"
        # every difference is 0.5, far outside +-0.1: no equivalence either
        assert a.verdict == (
            "inconclusive (p = 0.0312, Holm over 2: 0.0625; against ±0.1: p = 1, Holm over 2: 1)"
        )


def test_the_questions_use_only_the_seeds_where_every_compared_method_finished(tmp_path):
    # seed 3 has finetune and Online EWC but no P&C (a comparison stopped inside seed 3): it is
    # out of every question, Online EWC's too, though that pair could use it
    runs = []
    for seed, shift in enumerate((0.0, 0.4, -0.4, 0.2)):
        kept = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        kept["kb"][1][A] = 3 + shift
        ft = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        ft["kb"][1][A] = 1 + (10.0 if seed == 3 else shift)  # seed 3 would flip the sign
        arms = (("online-ewc", kept), ("finetune", ft)) + (
            (("progress-compress", kept),) * (seed < 3)
        )
        for method, scores in arms:
            runs.append(make_run(tmp_path, f"{method}_s{seed}", method, seed, scores))
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    assert comp.question_seeds == {0, 1, 2}
    answers = [a for a in comp.answers() if not isinstance(a, tuple)]
    assert [a.method for a in answers] == ["progress-compress", "online-ewc"]
    for a in answers:
        assert a.difference.n == 3 and a.difference.point == pytest.approx(0.5)
        assert a.improvement.point == pytest.approx(1.0)  # over seeds 0-2 only


def test_a_question_of_one_methods_own_metric_is_asked_against_zero(tmp_path):
    """baseline ZERO: the paired differences are the method's own per-seed means (here the keeper's
    final score, mean over A and B), tested against 0 with the same intervals and tests."""
    runs = []
    for seed, shift in enumerate((0.0, 0.4, -0.4, 0.2, -0.2)):
        pc = {k: [dict(e) for e in v] for k, v in PC.items()}
        pc["kb"][-1][A] = 3 + shift  # n(A) at the end: 0.5 + shift / 4
        runs.append(make_run(tmp_path, f"pc_s{seed}", "progress-compress", seed, pc))
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    own = questions.Question(
        "Is P&C's final ACC above 0?", "progress-compress", questions.ZERO, "final", 0.1
    )
    comp.questions = (own,)
    (a,) = comp.answers()
    final = {
        s: np.mean(list(v.values())) for s, v in comp.per_task("progress-compress", "final").items()
    }
    assert a.baseline == questions.ZERO and a.difference.n == 5
    assert a.difference.point == pytest.approx(np.mean(list(final.values())))
    assert a.means == (pytest.approx(a.difference.point), 0.0)
    assert a.p == pytest.approx(2 / 32)  # every seed's mean is above 0
    assert a.improvement.point == pytest.approx(1.0)


def test_holm_goes_over_each_family_of_questions_apart(tmp_path):
    """Two families: each answer's Holm p is over the asked questions of its own family (the
    revisit set: the paper's five, then the drop in each of three cycles)."""
    runs = [
        make_run(tmp_path, f"{name}_s{seed}", method, seed, scores)
        for seed in range(5)
        for name, method, scores in (("pc", "progress-compress", PC), ("ft", "finetune", FINETUNE))
    ]
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    q = questions.Question
    comp.questions = (
        q("final", "progress-compress", "finetune", "final", 0.1, family="one"),
        q("own", "progress-compress", questions.ZERO, "final", 0.1, family="one"),
        q("switch", "progress-compress", "finetune", "first_switch", 0.1, family="two"),
    )
    by_text = {a.question.text: a for a in comp.answers()}
    one = [by_text["final"], by_text["own"]]
    assert [a.asked for a in one] == [2, 2] and by_text["switch"].asked == 1
    assert [a.p_holm for a in one] == pytest.approx(holm([a.p for a in one]))
    assert by_text["switch"].p_holm == pytest.approx(by_text["switch"].p)
    revisits = questions.REVISIT_QUESTIONS
    assert [sum(x.family == f for x in revisits) for f in ("paper", "cycles")] == [5, 3]


def test_the_report_names_the_families_and_a_zero_question_reads_above_or_below_0():
    own = questions.Question("own", "progress-compress", questions.ZERO, "final", 0.1, family="a")
    lower = comparison.read(own, "progress-compress", questions.ZERO, [-0.5] * 6)
    assert lower.registered == "no: progress-compress below 0 (p = 0.0312)"
    other = questions.Question("other", "tapd-v1", "progress-compress", "final", 0.1, family="b")
    md = "\n".join(questions_table([lower, (other, "no tapd-v1 runs")]))
    assert "each family of questions apart: a (1 question), b (1 question)." in md
    assert "family" not in "\n".join(questions_table([lower]))
