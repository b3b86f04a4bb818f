"""The calibration's instruments on made-up runs with hand-computed values: A2C's bar and the rule
that picks a setting, the lambda curve and its rule, the power of the sign-flip test and Holm's
correction, and `bin/calibrate` over a sweep directory."""

import dataclasses
import json
import math

import pytest
from helpers import FINETUNE, NORM, PC, A, B, make_run  # n_A(s) = (s - 1) / 4, n_B(s) = s / 10

from tapd_jax.analysis import calibration, power, stability
from tapd_jax.analysis.runs import load_run
from tapd_jax.commands import calibrate


def test_the_bar_is_ac_lambda_between_the_points_read_off_its_curve():
    assert calibration.ac_lambda_bar(A, 1_000_000) == 10.0
    assert calibration.ac_lambda_bar(A, 600_000) == pytest.approx(4.5 + 0.5 * 5.5)
    assert calibration.ac_lambda_bar(B, 500_000) == pytest.approx(17.5 + 0.375 * 32.5)
    assert math.isnan(calibration.ac_lambda_bar(A, 100_000))  # before the first point read
    assert math.isnan(calibration.ac_lambda_bar("MinAtar/Freeway", 1_000_000))  # not read


# (lr, budget) -> per seed (A, B) scores; bars at 500k: A 6.5625, B 29.6875; at 1M: 10, 50
A2C = {
    (1e-3, 500_000): [(6, 20), (7, 25), (8, 30)],  # B fails
    (2e-3, 500_000): [(7, 30), (7, 33), (7, 36)],  # margins 1.067, 1.112: worst 1.067
    (4e-3, 500_000): [(8, 31), (8, 31), (8, 31)],  # 1.219, 1.044: better on average, worst 1.044
    (2e-3, 1_000_000): [(12, 60), (12, 60), (12, 60)],  # 1.2, 1.2: passes, at a larger budget
}


def _a2c_runs(root):
    for (lr, budget), per_seed in A2C.items():
        for seed, (a, b) in enumerate(per_seed):
            scores = {"active": [{A: a}, {B: b}]}
            make_run(
                root,
                f"a2c_s{seed}_lr={lr}_{budget}",
                "a2c",
                seed,
                scores,
                lr=lr,
                num_visits=1,
                num_env_steps_progress=budget,
            )


def test_the_rule_takes_the_smallest_budget_then_the_best_worst_game(tmp_path):
    _a2c_runs(tmp_path)
    runs = [load_run(p, []) for p in sorted(tmp_path.iterdir())]
    pts = calibration.points(runs, [])
    assert [(dict(p.setting)["lr"], p.budget) for p in pts] == [
        (1e-3, 500_000),
        (2e-3, 500_000),
        (4e-3, 500_000),
        (2e-3, 1_000_000),
    ]
    assert [p.passes([A, B]) for p in pts] == [False, True, True, True]
    chosen = calibration.choose(pts, [A, B])
    assert (dict(chosen.setting)["lr"], chosen.budget) == (2e-3, 500_000)
    assert calibration.reference_scores(chosen) == {A: 7.0, B: 33.0}
    assert pts[1].margin(B) == pytest.approx(33 / 29.6875)
    rows = calibration.table(pts)
    assert "| lr 0.001, 2 x 5, entropy 0.01, 500k | MinAtar/SpaceInvaders | 20.00 (s0)" in rows[3]
    assert rows[3].endswith("| 3 | 29.7 | no |")


AST, SEA = "MinAtar/Asterix", "MinAtar/Seaquest"


def test_a_budget_a_game_the_smallest_that_reaches_the_bar_and_has_learned(tmp_path):
    """Asterix at 500k clears AC(lambda)'s 0.5 but not `learned` (random 0.59 + 0.1 x (19 -
    0.59) = 2.431), at 1M both; Seaquest clears neither bar's pair at any budget tried; Breakout
    (the config's own budget, 300k) both. A run's game without a budget of its own is scored at
    num_env_steps_progress."""
    per_seed = {  # (budget of both new games) -> per seed (Asterix, Seaquest)
        500_000: [(1.0, 0.5), (3.0, 1.0)],  # Asterix mean 2.0 >= 0.5, < 2.431; Seaquest 0.75 >= 0.7
        1_000_000: [(3.0, 0.5), (4.0, 1.0)],  # Asterix 3.5: both; Seaquest 0.75 < 0.9
    }
    for budget, by_seed in per_seed.items():
        for seed, (a, s) in enumerate(by_seed):
            make_run(
                tmp_path,
                f"a2c_s{seed}_{budget}",
                "a2c",
                seed,
                {"active": [{AST: a}, {SEA: s}]},
                tasks=[AST, SEA],
                num_visits=1,
                num_env_steps_progress=300_000,
                task_env_steps_progress={AST: budget, SEA: budget},
            )
    for seed in (0, 1):
        make_run(
            tmp_path,
            f"a2c_s{seed}_b",
            "a2c",
            seed,
            {"active": [{A: 8.0}]},
            tasks=[A],
            num_visits=1,
            num_env_steps_progress=300_000,
        )
    dirs = sorted(tmp_path.iterdir())
    pts = calibration.points([load_run(p, []) for p in dirs], [])
    assert [(p.budget, sorted(p.scores)) for p in pts] == [
        (300_000, [A]),
        (500_000, [AST, SEA]),
        (1_000_000, [AST, SEA]),
    ]
    assert pts[1].learned_bar(AST) == pytest.approx(0.59 + 0.1 * (19.0 - 0.59))
    assert calibration.choose(pts, [A, AST, SEA]) is None  # no one budget holds every game
    chosen = calibration.choose_budgets(pts, [A, AST, SEA])
    assert chosen[A] is pts[0] and chosen[AST] is pts[2] and chosen[SEA] is None
    (tmp_path / "out").mkdir()
    md = calibrate.learner_report(dirs, tmp_path / "out").read_text()
    assert f"| {AST} | 1,000,000 |" in md and "| 3.50 [" in md
    assert f"| {SEA} | none of 500k, 1000k |" in md and "leaves the sequence" in md


def _pc(root, name, seed, lam, kb, active, method="progress-compress"):
    make_run(
        root,
        name,
        method,
        seed,
        {"kb": kb, "active": active} if active else {"kb": kb},
        ewc_lambda=lam,
        num_visits=1,
    )


def _curve_runs(root):
    # KB after A: n_A 1.0 (seed 0), 0.75 (seed 1); the active column scores 1.0 on A and on B
    active = [{A: 5, B: 1}, {A: 1, B: 10}]
    _pc(root, "l2_s0", 0, 2.0, [{A: 5, B: 0}, {A: 2, B: 9}], active)  # after B: 0.25, 0.9
    _pc(root, "l2_s1", 1, 2.0, [{A: 4, B: 0}, {A: 1, B: 8}], active)  # 0.0, 0.8
    _pc(root, "l200_s0", 0, 200.0, [{A: 5, B: 0}, {A: 5, B: 5}], active)  # 1.0, 0.5
    _pc(root, "l200_s1", 1, 200.0, [{A: 4, B: 0}, {A: 4, B: 4}], active)  # 0.75, 0.4
    _pc(root, "ewc_s0", 0, 2.0, [{A: 5, B: 0}, {A: 3, B: 10}], None, "online-ewc")  # 0.5, 1.0


def test_the_lambda_curve_and_its_rule_by_hand(tmp_path):
    _curve_runs(tmp_path)
    runs = [load_run(p, []) for p in sorted(tmp_path.iterdir())]
    pts = stability.curve(runs, NORM, [])
    assert [(p.method, p.ewc_lambda, len(p.runs)) for p in pts] == [
        ("online-ewc", 2.0, 1),
        ("progress-compress", 2.0, 2),
        ("progress-compress", 200.0, 2),
    ]
    ewc, low, high = pts
    # retention: a ratio of means, (0.25 + 0) / (1 + 0.75) (the mean of ratios would be 0.125)
    assert low.retention().point == pytest.approx(0.25 / 1.75)
    assert high.retention().point == pytest.approx(1.0)
    assert low.share().point == pytest.approx(0.85) and high.share().point == pytest.approx(0.45)
    assert low.acc().point == pytest.approx((0.575 + 0.4) / 2)
    assert high.acc().point == pytest.approx((0.75 + 0.575) / 2)
    assert not ewc.has_kb() and low.has_kb()
    assert ewc.retention().point == 0.5 and ewc.kept_b().point == 1.0
    assert stability.choose(pts)["progress-compress"] is high
    fidelity = stability.first_fidelity(pts)
    assert list(fidelity) == [("progress-compress", 10)]  # the one-network method has no KB
    assert fidelity[("progress-compress", 10)].point == pytest.approx(0.875)
    assert fidelity[("progress-compress", 10)].n == 2  # one a seed, not one a lambda and seed
    # finetune has no Fisher phase: one point at lambda 0 whatever its config says
    _pc(tmp_path / "ft", "ft_s0", 0, 200.0, [{A: 5, B: 0}, {A: 1, B: 10}], None, "finetune")
    (ft,) = stability.curve([load_run(tmp_path / "ft" / "ft_s0", [])], NORM, [])
    assert (ft.ewc_lambda, ft.label(), ft.retention().point) == (0.0, "finetune (no EWC)", 0.0)


def _point(lam, onset, accs):
    runs = tuple(stability.TwoTasks(i, 1.0, 1.0, 1.0, 1.0, 1.0, a) for i, a in enumerate(accs))
    setting = (("ewc_lambda", lam), ("num_env_steps_compress", 300), ("ewc_start", onset))
    return stability.CurvePoint("progress-compress", setting, runs)


def test_the_rule_skips_a_point_short_of_seeds_and_breaks_two_decimal_ties_early():
    first = _point(200.0, 0, [0.600, 0.604])  # mean 0.602
    later_onset = _point(200.0, 150, [0.602, 0.602])  # 0.602: the same, a later onset
    larger = _point(2000.0, 0, [0.604, 0.604])  # 0.604: higher, but 0.60 to two decimals
    short = _point(20000.0, 0, [0.9])  # the best mean, one seed of two: out
    pts = [first, later_onset, larger, short]  # curve's order: lambda, compress, onset
    assert stability.choose(pts)["progress-compress"] is first
    clear = _point(2000.0, 150, [0.62, 0.62])
    assert stability.choose([*pts, clear])["progress-compress"] is clear


def test_each_alternative_against_the_chosen_point_is_paired_by_seed():
    chosen = _point(200.0, 0, [0.6, 0.5, 0.7])
    other = _point(2000.0, 0, [0.4, 0.6, 0.7])  # -0.2, +0.1, 0.0 at seeds 0, 1, 2
    elsewhere = dataclasses.replace(_point(20.0, 0, [0.1]), method="online-ewc")
    ((point, iv),) = stability.against_chosen([chosen, other, elsewhere], chosen)
    assert point is other and iv.n == 3 and iv.point == pytest.approx(-0.1 / 3)
    assert iv.method.startswith("inverted sign-flip test")


def test_holm_adjusts_step_down_by_hand():
    # sorted 0.01, 0.03, 0.04 -> 3 x 0.01, max(0.03, 2 x 0.03), max(0.06, 1 x 0.04)
    assert power.holm([0.01, 0.04, 0.03, math.nan])[:3] == pytest.approx([0.03, 0.06, 0.06])
    assert math.isnan(power.holm([0.01, math.nan])[1])
    assert power.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_the_sign_flip_power_has_its_size_and_matches_the_t_test():
    # at d = 0 the exact test of 10 pairs rejects 50 of its 1024 equally likely p-values < 0.05
    assert power.sign_flip_power(0.0, 10, 0.05) == pytest.approx(50 / 1024, abs=0.012)
    assert power.sign_flip_power(1.0, 10, 0.05) == pytest.approx(0.8, abs=0.05)  # t: d = 0.99
    assert power.detectable(10, 0.05) == pytest.approx(power.t_detectable(10, 0.05), rel=0.1)
    assert power.detectable(5, 0.05) == math.inf  # 2 / 2^5 > 0.05: no pattern is rare enough
    assert power.seeds_needed(power.detectable(10, 0.0125), 0.0125) in (9, 10)
    sd = power.paired_sd([1.0, 2.0, 3.0, math.nan], [0.0, 0.0, 0.0, 1.0])
    assert (sd.point, sd.n) == (1.0, 3)
    # chi-square interval of 2 degrees of freedom: sqrt(2 / 7.3778), sqrt(2 / 0.050636)
    assert (sd.low, sd.high) == pytest.approx((0.52066, 6.28467), abs=1e-4)


def test_bin_calibrate_writes_both_reports_and_refuses_what_is_not_there(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    _a2c_runs(sweep / "runs")
    (sweep / "sweep.json").write_text(json.dumps({}))
    assert calibrate.main(["learner", str(sweep), "--out", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "calibration.md").read_text()
    assert "**lr 0.002, 2 x 5, entropy 0.01, 500k**" in md
    assert "MinAtar/Breakout: 7, MinAtar/SpaceInvaders: 33" in md
    assert (tmp_path / "out" / "calibration.png").is_file()
    _curve_runs(tmp_path / "curve")
    runs = sorted((tmp_path / "curve").iterdir())
    assert calibrate.main(["lambda", *map(str, runs), "--out", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "lambda.md").read_text()
    assert "- progress-compress: progress-compress, lambda 200," in md
    assert (tmp_path / "out" / "lambda_curve.png").is_file()
    capsys.readouterr()
    assert calibrate.main(["learner", str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("bin/calibrate: error: no such directory")


def test_the_pilot_design_from_paired_differences_by_hand(tmp_path):
    from tapd_jax.analysis.comparison import Comparison

    runs = []
    for seed, gap in enumerate((0.0, 0.4, -0.4, 0.8)):
        pc = {k: [dict(e) for e in v] for k, v in PC.items()}
        pc["kb"][1][A] = 3 + gap  # first switch of A: (2 + gap) / 4 above finetune's
        ft = {"kb": [dict(e) for e in FINETUNE["kb"]]}
        runs.append(make_run(tmp_path, f"pc_s{seed}", "progress-compress", seed, pc))
        runs.append(make_run(tmp_path, f"ft_s{seed}", "finetune", seed, ft))
    comp = Comparison([load_run(p, []) for p in runs], NORM)
    (row,) = power.design(comp, pairs=10)  # the one question these methods can answer
    assert row["answer"].difference.point == pytest.approx(0.55)  # 0.5, 0.6, 0.4, 0.7
    assert row["sd"].point == pytest.approx(0.129099, abs=1e-6) and row["level"] == 0.05
    assert row["detectable"] == pytest.approx(power.detectable(10, 0.05) * 0.129099, abs=1e-5)
    assert row["needed"] == 6  # 5 pairs cannot reach p < 0.05; 6 detect 4.3 SD_d for sure
