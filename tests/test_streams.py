"""Common random numbers: every random stream is keyed by what the phase is (seed, label, task,
visit, stream, draw), so the methods whose first phase is a progress phase on the first task run
the same computation there, at the same seed."""

import csv
from pathlib import Path

import jax
import numpy as np
import pytest

from tapd_jax.envs.games import run_spec
from tapd_jax.experiment import methods
from tapd_jax.experiment.config import load
from tapd_jax.experiment.methods import Phase
from tapd_jax.experiment.streams import STREAMS, phase_key, phase_seed
from tapd_jax.training.learners import RunSteps
from tapd_jax.training.loop import begin_phase
from tapd_jax.training.phases import PHASE_KINDS
from tapd_jax.training.runner import Runner

ROOT = Path(__file__).resolve().parent.parent
TINY = str(ROOT / "tests" / "minatar_tiny.yaml")
# the registry's methods whose first phase is a progress phase on the first task (TAPD's is its
# task-agnostic phase)
FIRST_PROGRESS = tuple(
    name
    for name in methods.METHODS
    if methods.schedule(load(TINY, {"method": name}))[0].label == "progress"
)
# timing, and the norm of every parameter (P&C's and A2C's active column also carries adaptors,
# unused before the KB holds a compress)
NOT_COMPARED = {"steps_per_s", "wall_s", "param_norm"}


def test_every_stream_of_every_phase_has_its_own_seed():
    phases = [
        Phase(kind, task, visit, 1, agnostic=agnostic)
        for kind in ("progress", "compress", "fisher", "explore")
        for task in ("MinAtar/Breakout", "MinAtar/SpaceInvaders")
        for visit in (0, 1)
        for agnostic in (False, True)
    ]
    seeds = {(p, s, d): phase_seed(0, p, s, d) for p in phases for s in STREAMS for d in (0, 40)}
    assert len(set(seeds.values())) == len(seeds)
    assert phase_seed(1, phases[0], "act") != phase_seed(0, phases[0], "act")
    # the progress kinds of the methods share their label, so their streams
    kinds = [Phase(k, "MinAtar/Breakout", 0, 1) for k in ("progress", "progress_ewc")]
    assert phase_seed(0, kinds[0], "env") == phase_seed(0, kinds[1], "env")
    with pytest.raises(ValueError, match="unknown random stream"):
        phase_seed(0, phases[0], "noise")


def _trained_network(carry):
    """The parameters a progress-kind phase trains, without the active column's adaptors (unused
    before the KB holds a compress)."""
    params = next(
        getattr(carry, name).params
        for name in ("active", "network", "column")
        if hasattr(carry, name)
    )
    return {
        jax.tree_util.keystr(path): np.asarray(leaf)
        for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]
        if "lat" not in jax.tree_util.keystr(path)
    }


def test_each_method_begins_its_first_phase_from_the_same_column_and_key(tmp_path):
    cfg0 = load(TINY)
    steps = RunSteps.build(cfg0, run_spec(cfg0.tasks))
    starts = {}
    for name in FIRST_PROGRESS:
        cfg = load(TINY, {"method": name, "seed": 3})
        phase = methods.schedule(cfg)[0]
        assert (phase.label, phase.task, phase.visit) == ("progress", cfg.tasks[0], 0)
        learner = PHASE_KINDS[phase.kind](RunSteps(**{**vars(steps), "cfg": cfg}))
        runner = Runner(cfg, tmp_path / name, progress_bar=False, tensorboard=False)
        agent, position = begin_phase(learner, phase, runner.agent, runner.position, cfg.seed)
        carry = learner.init(agent, position, phase)
        assert not position.laterals
        starts[name] = (_trained_network(carry), np.asarray(carry.key))
    first, first_key = starts[FIRST_PROGRESS[0]]
    for name, (network, key) in starts.items():
        assert network.keys() == first.keys(), name
        for path in first:
            np.testing.assert_array_equal(network[path], first[path], err_msg=f"{name} {path}")
        np.testing.assert_array_equal(key, first_key, err_msg=name)
    assert np.any(first_key != np.asarray(phase_key(4, methods.schedule(cfg0)[0], "act")))


def _rows(path: Path, phase_index: int) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [
            {k: v for k, v in r.items() if k not in NOT_COMPARED}
            for r in csv.DictReader(f)
            if int(r["phase_index"]) == phase_index
        ]


@pytest.mark.slow
def test_the_methods_first_progress_phase_logs_and_scores_the_same(tmp_path):
    """The whole runs, one task and one visit each: the first phase's training rows (losses,
    entropy, scores) and the learner's first-visit score are the same in every method. L2-init's
    pull, at 0, still adds its zero gradient inside another compiled program: its rows equal the
    others' to float rounding (1 ulp of the gradient norm here), not to the bit."""
    rows, scores = {}, {}
    for name in FIRST_PROGRESS:
        cfg = load(
            TINY,
            {
                "method": name,
                "seed": 3,
                "tasks": ["MinAtar/Breakout"],
                "num_visits": 1,
                "l2_init_coef": 0.0,
            },
        )
        run_dir = tmp_path / name
        Runner(cfg, run_dir, progress_bar=False, tensorboard=False).run()
        rows[name] = _rows(run_dir / "train_progress.csv", 0)
        learner = methods.METHODS[name].learner
        with (run_dir / "results.csv").open(newline="") as f:
            (scores[name],) = [r["score"] for r in csv.DictReader(f) if r["network"] == learner]
    first = FIRST_PROGRESS[0]
    assert len(rows[first]) == 10 and float(scores[first]) > 0
    for name in FIRST_PROGRESS[1:]:
        assert len(rows[name]) == len(rows[first]), name
        for mine, theirs in zip(rows[name], rows[first], strict=True):
            common = mine.keys() & theirs.keys()
            assert {"loss", "entropy", "recent_score"} <= common
            if name == "l2-init":
                for k in common - {"phase", "task"}:
                    np.testing.assert_allclose(float(mine[k]), float(theirs[k]), rtol=1e-5)
            else:
                assert {k: mine[k] for k in common} == {k: theirs[k] for k in common}, name
        assert scores[name] == scores[first], name


def test_a_phase_envs_are_seeded_by_what_it_is_not_where_it_falls(monkeypatch, tmp_path):
    """The collector of P&C's first visit to the second task (phase 4 of its schedule) gets the
    seed finetune's (phase 2) gets: that of (progress, task, visit), never the phase's index."""
    import tapd_jax.training.loop as loop

    seeds = {}

    class Seen(Exception):
        pass

    def spy(cfg, task, seed, snapshot):
        seeds[name] = seed
        raise Seen

    monkeypatch.setattr(loop, "make_collector", spy)
    for name in ("progress-compress", "finetune"):
        cfg = load(TINY, {"method": name})
        index, phase = next(
            (i, p) for i, p in enumerate(methods.schedule(cfg)) if p.task == cfg.tasks[1]
        )
        runner = Runner(cfg, tmp_path / name, progress_bar=False, tensorboard=False)
        position = runner.position.replace(phase_index=index, phase_steps_done=40)
        with pytest.raises(Seen):
            loop.run_rollouts(runner.learners[phase.kind], phase, None, None, position, runner)
    assert seeds["progress-compress"] == seeds["finetune"] == phase_seed(0, phase, "env", 40)
