"""Each method's state its own (core.state.PARTS): the parts a method's agent holds, what a
checkpoint records of them, the one-line refusal of another method's checkpoint, and an old
(format 5) checkpoint whose KB was Online EWC's one network, restored as that network."""

from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import cartpole_a2c

from tapd_jax.core.spec import EnvSpec
from tapd_jax.experiment.config import METHOD_NAMES, Config, from_dict
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.checkpoint import CheckpointError
from tapd_jax.training.phases import fresh_agent, restore_agent

SPEC = EnvSpec((4,), np.dtype(np.float32), 2)  # CartPole's
CFG = dict(tasks=("CartPole-v1",), mlp_hidden=(4,), num_processes=2)
KB_METHOD = {"active", "kb", "lateral_kb", "fisher", "anchor"}
# by hand, from the phase kinds of each method's schedule and the learners' parts
PARTS = {
    "tapd": KB_METHOD | {"forward", "intrinsic"},
    "progress-compress": KB_METHOD,
    "online-ewc": {"network", "fisher", "anchor"},
    "progressive-nets": set(),  # columns, added one a task (none before the first)
    "finetune": {"network"},
    "l2-init": {"network"},
    "a2c": {"active"},
}
OLD = Path(__file__).parent / "data" / "checkpoint_v5_online_ewc"


def _cfg(method: str) -> Config:
    return from_dict({**CFG, "method": method})


def test_each_methods_agent_holds_its_parts_and_only_those():
    assert set(PARTS) == set(METHOD_NAMES)
    for method, parts in PARTS.items():
        agent = fresh_agent(_cfg(method), SPEC)
        assert set(agent.parts) == parts, method
        for absent in {"active", "kb", "network", "forward", "intrinsic"} - parts:
            assert getattr(agent, absent) is None, (method, absent)
    # the KB and the one network draw from one split of the seed: they start alike
    kb = fresh_agent(_cfg("progress-compress"), SPEC).kb.params
    network = fresh_agent(_cfg("online-ewc"), SPEC).network.params
    jax.tree.map(np.testing.assert_array_equal, kb, network)
    with pytest.raises(ValueError, match="no KB nor one network"):
        _ = fresh_agent(_cfg("a2c"), SPEC).keeper


def test_a_schedule_of_other_kinds_adds_their_parts(tmp_path):
    """bin/bench runs its own phases on a method's config: an explore phase on P&C's config
    needs TAPD's forward model and intrinsic statistics."""
    agent = fresh_agent(_cfg("progress-compress"), SPEC, kinds={"explore"})
    assert set(agent.parts) == KB_METHOD | {"forward", "intrinsic"}
    from tapd_jax.experiment.methods import Phase
    from tapd_jax.training.runner import Runner

    explore = [Phase("explore", "CartPole-v1", 0, 100, agnostic=True)]
    runner = Runner(
        _cfg("progress-compress"),
        tmp_path,
        schedule=explore,
        progress_bar=False,
        tensorboard=False,
        save_checkpoints=False,
    )
    assert runner.agent.forward is not None and runner.agent.intrinsic is not None
    runner.close()


def test_a_checkpoint_records_its_parts_and_another_methods_is_refused(tmp_path):
    saver = ckpt.Checkpointer(tmp_path)
    a2c = _cfg("a2c")
    path = saver.save(5, fresh_agent(a2c, SPEC), {"config": a2c.to_dict()}, permanent=True)
    saver.close()
    meta = ckpt.read_meta(path)
    assert meta["format_version"] == ckpt.FORMAT_VERSION and meta["state_parts"] == ["active"]
    back = ckpt.restore(path, fresh_agent(a2c, SPEC))
    assert back.parts == ("active",)
    for method, has in (
        ("progress-compress", "active, anchor, fisher, kb, lateral_kb"),
        ("progressive-nets", "columns only"),
    ):
        with pytest.raises(CheckpointError) as e:
            ckpt.restore(path, fresh_agent(_cfg(method), SPEC))
        assert "\n" not in str(e.value)
        assert f"it holds active; this run's method has {has} (a checkpoint of another" in str(
            e.value
        )


def test_a_format_5_checkpoint_of_online_ewc_restores_its_kb_as_the_one_network():
    """tests/data/checkpoint_v5_online_ewc: written by the code of 89bfa18 (format 5, every part,
    Online EWC's network held as the KB), its KB, Fisher and anchor made unlike a fresh agent's
    (KB 2 theta + 0.25, Fisher 0.125, anchor KB - 1; expected.npz holds the KB and anchor)."""
    path = OLD / "checkpoints" / "7"
    meta = ckpt.read_meta(path)
    assert meta["format_version"] == 5 and "state_parts" not in meta
    back = restore_agent(path, _cfg("online-ewc"), SPEC, meta)
    assert set(back.parts) == PARTS["online-ewc"]
    expected = np.load(OLD / "expected.npz")
    leaves = jax.tree.leaves(back.network.params)
    for i, leaf in enumerate(leaves):
        np.testing.assert_array_equal(np.asarray(leaf), expected[f"kb_{i}"])
    for i, leaf in enumerate(jax.tree.leaves(back.anchor)):
        np.testing.assert_array_equal(np.asarray(leaf), expected[f"anchor_{i}"])
    assert all(np.all(np.asarray(f) == 0.125) for f in jax.tree.leaves(back.fisher))
    # the same old checkpoint, read as another method's, keeps that method's parts only
    assert restore_agent(path, _cfg("a2c"), SPEC, meta).parts == ("active",)


def test_a_resumed_run_of_before_design_files_keeps_its_reports_keys(tmp_path, monkeypatch):
    """Its config.yaml is written again on resume: the `reference_scores` and `questions` its
    checkpoint's config recorded stay there (its old report reads them: analysis.design)."""
    import shutil

    import yaml

    from tapd_jax.commands import train
    from tapd_jax.training.runner import Runner

    assert train.main(cartpole_a2c(tmp_path, "r", 1, 2000, "--checkpoint-every", "1000")) == 0
    shutil.rmtree(tmp_path / "r" / "checkpoints" / "2000")  # the run is then unfinished
    read = ckpt.read_meta
    old_keys = {"reference_scores": {"CartPole-v1": 200.0}, "questions": "sequence"}

    def as_before(path):
        meta = read(path)
        return {**meta, "config": {**meta["config"], **old_keys}}

    monkeypatch.setattr(ckpt, "read_meta", as_before)
    Runner.resume(tmp_path / "r", progress_bar=False, tensorboard=False)
    saved = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())
    assert {k: saved[k] for k in old_keys} == old_keys
