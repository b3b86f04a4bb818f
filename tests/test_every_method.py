"""Every method of the registry trained once on the tiny MinAtar config (two tasks, one visit), in
this process, by the body of the sweep's Ray task: what each run wrote, the sweep's report, and
bin/evaluate and bin/report over the runs."""

import json
import math

import pytest
from helpers import assert_every_phase_once, read_csv, sweep_of_every_method

from tapd_jax.commands import evaluate as evaluate_command
from tapd_jax.commands import report as report_command
from tapd_jax.commands import sweep
from tapd_jax.experiment.methods import METHODS, SWEEP_METHODS

TASKS = ("MinAtar/Breakout", "MinAtar/SpaceInvaders")


@pytest.fixture(scope="module")
def every_method(tmp_path_factory):
    """(sweep dir, {sweep name: run dir}) (helpers.sweep_of_every_method)."""
    return sweep_of_every_method(tmp_path_factory.mktemp("every-method") / "sweep")


@pytest.mark.slow
def test_every_method_of_the_registry_runs_end_to_end_into_the_report(every_method, capsys):
    """bin/sweep's default grid holds every method of the registry (TAPD once per variation), and
    each trains to its end on the tiny MinAtar config (one visit) and into the sweep's report."""
    out, runs = every_method
    assert {keys["method"] for keys in SWEEP_METHODS.values()} == set(METHODS)
    assert sorted(runs) == sorted(v for m in METHODS.values() for v in m.sweep_variants())
    for run in runs.values():
        assert sweep.run_state(run)[0] == "finished", run
        assert_every_phase_once(run)

    # the task-agnostic phase of each variation (tiny: agnostic games Breakout and Asterix, 2 draws)
    explore = read_csv(runs["tapd-v1"] / "train_agnostic_explore.csv")
    assert {r["task"] for r in explore} <= {"MinAtar/Breakout", "MinAtar/Asterix"}
    assert len({(r["task"], r["visit"]) for r in explore}) == 2
    assert all(
        math.isfinite(float(r["intrinsic_reward"])) and float(r["feature_std"]) >= 0
        for r in explore
    )
    assert len({r["visit"] for r in read_csv(runs["tapd-v1"] / "train_agnostic_compress.csv")}) == 2
    for variation, draws in (("tapd-v2", 2), ("tapd-v3", 1)):
        explore = read_csv(runs[variation] / "train_agnostic_explore.csv")
        assert {r["task"] for r in explore} == {"MinAtar/Breakout"} and len(
            {r["visit"] for r in explore}
        ) == draws
    # each task visit x each task x (active, KB)
    assert len(read_csv(runs["tapd-v1"] / "results.csv")) == 2 * 2 * 2
    assert len(read_csv(runs["progressive-nets"] / "columns.csv")) == 2
    fine = read_csv(runs["finetune"] / "train_progress.csv")
    assert {r["task"] for r in fine} == {"MinAtar/Breakout", "MinAtar/SpaceInvaders"}
    assert {r["ewc_on"] for r in fine} == {"0.0"}
    # L2-init is finetune pulled toward theta_0, which it draws again each phase: at its first
    # update theta is theta_0 (no pull: finetune's loss, to float32 rounding, as its own XLA
    # program sums it), and the pull grows after it
    l2 = read_csv(runs["l2-init"] / "train_progress.csv")
    assert float(l2[0]["l2_init"]) == 0.0
    assert float(l2[0]["loss"]) == pytest.approx(float(fine[0]["loss"]), rel=1e-6)
    assert all(float(r["l2_init"]) > 0 for r in l2[1:])

    md = (out / "report" / "report.md").read_text()
    for label in runs:
        if label != "a2c":  # plain A2C keeps no network across tasks: no row of the table
            assert f"| *{label}* |" in md and f"| {label} | progress |" in md, label
    for fig in (
        "learning_curves.png",
        "forward_transfer.png",
        "agnostic_phase.png",
        "first_visit_curves.png",
    ):
        assert (out / "report" / fig).stat().st_size > 10_000
    sweep_md = (out / "report" / "sweep.md").read_text()
    assert [ln for ln in sweep_md.splitlines() if ln.startswith("## ")][0] == "## The questions"
    assert "| finetune | Breakout | 1: after SpaceInvaders v1 |" in sweep_md
    assert "### Forward transfer" in sweep_md and "| tapd-v1 | " in sweep_md

    # their evaluations score their own networks: the KB, or the columns, or the KB and the active
    both = ("MinAtar/Breakout", "MinAtar/SpaceInvaders")
    for method, games, networks in (
        ("online-ewc", both, {"kb"}),
        ("progressive-nets", both, {"column"}),  # each task scored by its own column
        ("finetune", both, {"kb"}),
        ("tapd-v3", ("MinAtar/SpaceInvaders",), {"active", "kb"}),
    ):
        args = ["--checkpoint", str(runs[method]), "--episodes", "1", "--games", ",".join(games)]
        assert evaluate_command.main(args) == 0, method
        rows = [ln.split()[:2] for ln in capsys.readouterr().out.splitlines()]
        assert sorted(tuple(r) for r in rows if r[0].startswith("MinAtar/")) == sorted(
            (g, n) for g in games for n in networks
        ), method


@pytest.mark.slow
def test_progress_compress_logs_then_evaluate_a_boundary_and_report(every_method, tmp_path, capsys):
    """The tiny P&C run (conftest's every_method: two tasks, one visit): what it logged, then
    bin/evaluate at a mid-run boundary and bin/report over it."""
    run = every_method[1]["progress-compress"]
    results = read_csv(run / "results.csv")
    seen = {(r["after_task"], r["visit"], r["eval_task"], r["network"]) for r in results}
    assert seen == {(a, "0", e, n) for a in TASKS for e in TASKS for n in ("active", "kb")}
    assert len(results) == 8
    for r in results:
        assert int(r["agent_steps"]) == 80
        if int(r["episodes"]):
            assert math.isfinite(float(r["score"])), r  # finite where an episode completed

    compress = read_csv(run / "train_compress.csv")
    assert len(compress) == 2 * 5  # 2 compresses of 5 rollouts of 8 x 5 env steps
    first, second = compress[:5], compress[5:]
    assert all(float(r["ewc_on"]) == 0.0 and float(r["ewc"]) == 0.0 for r in first)
    for i, r in enumerate(second):
        on = i >= 2  # the phase has passed ewc_start=80 env steps from its third rollout on
        assert float(r["ewc_on"]) == float(on)
        assert (float(r["ewc"]) > 0.0) == on
    assert len(read_csv(run / "train_fisher_estimate.csv")) == 2

    # a mid-run boundary: the end of the first task visit: 400 + 200 + 80 (64 Fisher samples,
    # 2 rollouts) env steps.
    # bin/evaluate with the run's seed and eval steps gives exactly the in-training evaluation.
    boundary = run / "checkpoints" / "680"
    out = tmp_path / "eval.json"
    args = ["--checkpoint", str(boundary), "--steps", "80", "--games", ",".join(TASKS)]
    assert evaluate_command.main([*args, "--network", "both", "--json", str(out)]) == 0
    got = {
        (r["game"], r["network"]): (r["episodes"], r["mean"])
        for r in json.loads(out.read_text())["results"]
    }
    want = {
        (r["eval_task"], r["network"]): (int(r["episodes"]), float(r["score"]))
        for r in results
        if r["phase_index"] == "3"
    }
    assert got.keys() == want.keys()
    for k in want:
        assert got[k][0] == want[k][0] and (got[k][1] == want[k][1] or math.isnan(want[k][1])), (
            k,
            got[k],
            want[k],
        )

    assert report_command.main([str(run), "--out", str(tmp_path / "report")]) == 0
    md = (tmp_path / "report" / "report.md").read_text()
    assert (
        "| *progress-compress* |" in md and "KB after each task visit" in md and "## Compute" in md
    )
    for fig in ("learning_curves.png", "forward_transfer.png"):
        assert (tmp_path / "report" / fig).stat().st_size > 10_000
