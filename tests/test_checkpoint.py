import json
from pathlib import Path

import jax
import numpy as np
import pytest

from tapd_jax.core.state import networks
from tapd_jax.core.steps import make_a2c_steps
from tapd_jax.envs.games import ATARI_SPEC
from tapd_jax.experiment.config import Config, from_saved
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams


def _trained_agent(cfg, steps):
    agent = fresh_agent(cfg, ATARI_SPEC)
    from helpers import rollout

    batch = rollout(2, 2, rewards=np.ones((2, 2)), terminals=np.zeros((2, 2)))
    active, _ = steps.update(agent.active, agent.kb.params, batch, laterals=True)
    return agent.replace(active=active)  # optimiser state is non-trivial now


def test_a_restored_state_calls_the_programs_a_fresh_one_compiled(tmp_path):
    """Restored arrays are not committed to a device, as fresh ones are not: a jitted function
    called on a fresh state and then on the restored one compiles once (a committed argument is
    another signature: every program of a resumed run compiled again)."""
    cfg = Config(num_processes=2)
    fresh = fresh_agent(cfg, ATARI_SPEC)
    saver = ckpt.Checkpointer(tmp_path)
    saver.save(8, fresh, {"config": cfg.to_dict()}, permanent=True)
    saver.close()
    restored = ckpt.restore(ckpt.resolve(tmp_path), fresh)
    total = jax.jit(lambda agent: sum(x.sum() for x in jax.tree.leaves(agent.active.params)))
    total(fresh)
    total(restored)
    assert total._cache_size() == 1
    assert not any(x.committed for x in jax.tree.leaves(restored))


def test_save_restore_identical_arrays_and_next_action(tmp_path):
    cfg = Config(num_processes=2, seed=3)
    steps = make_a2c_steps(networks(hyperparams(cfg).network, ATARI_SPEC)[0], hyperparams(cfg))
    agent = _trained_agent(cfg, steps)
    saver = ckpt.Checkpointer(tmp_path, keep=2)
    path = saver.save(1234, agent, {"config": cfg.to_dict(), "laterals": True}, permanent=True)
    saver.close()

    restored = ckpt.restore(
        ckpt.resolve(tmp_path), fresh_agent(Config(num_processes=2, seed=99), ATARI_SPEC)
    )
    flat_a, tree_a = jax.tree.flatten(agent)
    flat_b, tree_b = jax.tree.flatten(restored)
    assert tree_a == tree_b
    for a, b in zip(flat_a, flat_b, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)

    obs = np.random.default_rng(1).integers(0, 256, (2, 4, 84, 84), dtype=np.uint8)
    a1 = steps.act(agent.active.params, agent.kb.params, obs, agent.key, laterals=True)
    a2 = steps.act(restored.active.params, restored.kb.params, obs, restored.key, laterals=True)
    np.testing.assert_array_equal(a1[0], a2[0])
    np.testing.assert_array_equal(a1[2], a2[2])

    meta = ckpt.read_meta(path)
    assert meta["format_version"] == ckpt.FORMAT_VERSION and meta["env_step"] == 1234
    assert from_saved(meta["config"]) == cfg


def _steps(run_dir) -> list[int]:
    """The env steps of the checkpoints under their step names."""
    return sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())


def test_pruning_keeps_permanent_ones_and_the_last_periodic(tmp_path):
    cfg = Config(num_processes=2)
    agent = fresh_agent(cfg, ATARI_SPEC)
    saver = ckpt.Checkpointer(tmp_path, keep=2)
    for step, boundary in [(10, False), (20, True), (30, False), (40, False), (50, False)]:
        saver.save(step, agent, {"config": cfg.to_dict()}, permanent=boundary)
    saver.close()
    assert _steps(tmp_path) == [20, 40, 50]
    assert ckpt.resolve(tmp_path).name == "50"
    # a resumed run's checkpointer learns which of the earlier ones are permanent from their meta
    saver = ckpt.Checkpointer(tmp_path, keep=2)
    saver.save(60, agent, {"config": cfg.to_dict()}, permanent=True)
    saver.save(70, agent, {"config": cfg.to_dict()}, permanent=False)
    saver.close()
    assert _steps(tmp_path) == [20, 50, 60, 70]


def test_bad_checkpoints_give_checkpoint_errors(tmp_path):
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint found"):
        ckpt.resolve(tmp_path)
    cfg = Config(num_processes=2)
    saver = ckpt.Checkpointer(tmp_path)
    path = saver.save(5, fresh_agent(cfg, ATARI_SPEC), {"config": cfg.to_dict()}, permanent=True)
    saver.close()
    meta_file = next((path / "meta").glob("*"))
    data = json.loads(meta_file.read_text())
    meta_file.write_text(json.dumps({**data, "format_version": 999}))
    with pytest.raises(ckpt.CheckpointError, match="format version 999"):
        ckpt.read_meta(path)
    with pytest.raises(ckpt.CheckpointError, match="format version 999"):
        ckpt.restore(path, fresh_agent(cfg, ATARI_SPEC))
    meta_file.write_text(json.dumps(data))
    # a state that does not fit the target (CartPole networks) is refused, not mis-restored
    from tapd_jax.envs.games import env_spec

    with pytest.raises(ckpt.CheckpointError, match="does not restore"):
        ckpt.restore(path, fresh_agent(Config(), env_spec("CartPole-v1")))


class _Killed(BaseException):
    """The process dying at this point (a BaseException: no `except Exception` on the way stops
    it)."""


def test_a_kill_while_a_checkpoint_is_deleted_leaves_no_broken_one_under_a_step_name(
    tmp_path, monkeypatch
):
    """Pruning deletes checkpoints; a deletion is many file removals, and a kill among them once
    left a half-deleted checkpoint under its step name, which the resumed run then failed to read
    (the SIGKILL test, seen once). Here the removal dies after the files of `meta/` are gone."""
    import shutil

    cfg = Config(num_processes=2)
    agent = fresh_agent(cfg, ATARI_SPEC)
    meta = {"config": cfg.to_dict()}
    saver = ckpt.Checkpointer(tmp_path, keep=1)
    saver.save(10, agent, meta, permanent=False)

    def removal_killed_midway(path, *args, **kwargs):
        for f in Path(path).rglob("*"):
            if f.is_file() and "meta" in f.parent.name:
                f.unlink()
        raise _Killed

    monkeypatch.setattr(shutil, "rmtree", removal_killed_midway)
    with pytest.raises(_Killed):
        saver.save(20, agent, meta, permanent=False)  # prunes 10
    monkeypatch.undo()
    assert _steps(tmp_path) == [20]
    restored = ckpt.restore(tmp_path / "checkpoints" / "20", agent)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(agent), strict=True)
    )
    again = ckpt.Checkpointer(
        tmp_path, keep=1
    )  # the resumed run: clears what the kill left, prunes as before
    again.save(30, agent, meta, permanent=False)
    again.close()
    assert _steps(tmp_path) == [30] and not (tmp_path / "checkpoints" / ckpt.TRASH).exists()


def _replaced_until_killed(run, k, agent, meta, monkeypatch) -> bool:
    """A checkpoint at env step 10 ("old"), then its replacement ("new") dying just before its
    k-th os.rename -> whether the replacement completed before that."""
    import os

    saver = ckpt.Checkpointer(run, keep=1)
    saver.save(10, agent, {**meta, "which": "old"}, permanent=False)
    rename, calls = os.rename, []

    def rename_killed(*args, **kwargs):
        calls.append(args)
        if len(calls) == k:
            raise _Killed
        return rename(*args, **kwargs)

    monkeypatch.setattr(os, "rename", rename_killed)
    try:
        saver.save(10, agent, {**meta, "which": "new"}, permanent=False)
        return True
    except _Killed:
        return False
    finally:
        monkeypatch.undo()


def test_a_kill_while_a_checkpoint_is_replaced_leaves_the_old_or_the_new_one(tmp_path, monkeypatch):
    """An evaluate phase takes no env steps, so the checkpoint after it replaces the one at the same
    env step. The replacement once deleted the old one before writing the new: a kill between the
    two left the run without that checkpoint (a sweep then began the run again from zero). Here the
    replacement dies just before its k-th rename (Orbax commits a write by renames, a deletion is
    one), for every k until one completes: the newest checkpoint is then the old one or the new
    one, whole, never the old one again once the new one was found, and a resumed run goes on."""
    import itertools

    cfg = Config(num_processes=2)
    agent = fresh_agent(cfg, ATARI_SPEC)
    meta = {"config": cfg.to_dict()}
    found = []
    for k in itertools.count(1):
        run = tmp_path / str(k)
        completed = _replaced_until_killed(run, k, agent, meta, monkeypatch)
        newest = ckpt.resolve(run)
        found.append(ckpt.read_meta(newest)["which"])
        restored = ckpt.restore(newest, agent)
        assert all(
            np.array_equal(a, b)
            for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(agent), strict=True)
        )
        # the resumed run: Runner.resume makes its Checkpointer between resolving and restoring
        again = ckpt.Checkpointer(run, keep=2)
        assert ckpt.resolve(run) == newest
        again.save(20, agent, {**meta, "which": "later"}, permanent=False)
        again.close()
        assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["10", "20"]
        assert ckpt.read_meta(run / "checkpoints" / "10")["which"] == found[-1]
        if completed:
            break
    old = found.count("old")
    assert old > 0 and found == ["old"] * old + ["new"] * (len(found) - old), found
