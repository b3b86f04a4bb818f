"""W&B logging (training/wandb_sink.py) on tiny runs, offline: what the W&B run holds, and a W&B
that fails leaves the run going with one warning line."""

import json
import struct

import pytest
from helpers import TINY, read_csv

from tapd_jax.commands import train as train_command
from tapd_jax.training import wandb_sink

wandb = pytest.importorskip("wandb")

ARGS = [
    "--config",
    str(TINY),
    "--method",
    "a2c",
    "--tasks",
    "MinAtar/Breakout",
    "--num-visits",
    "1",
    "--no-progress",
    "--no-tensorboard",
]


def _records(run_dir):
    """(config, history rows) of the run's offline W&B run, read back from its .wandb file: W&B's
    LevelDB-log framing (a 7-byte file header; 32 KiB blocks of records, each a 7-byte header of
    checksum, length and type: full, or first, middle and last pieces) around protobuf Records."""
    from wandb.proto import wandb_internal_pb2

    (path,) = (run_dir / "wandb").glob("offline-run-*/run-*.wandb")
    data, block, pos = path.read_bytes(), 32768, 7
    assert data[:4] == b":W&B"
    pieces, whole = b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if left < 7 or (length, kind) == (0, 0):  # the block's zero-padded end
            pos += left
            continue
        pieces += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # full, last
            whole.append(pieces)
            pieces = b""
    config, rows = {}, []
    for raw in whole:
        record = wandb_internal_pb2.Record()
        record.ParseFromString(raw)
        if record.HasField("run"):
            for item in record.run.config.update:  # a key's value, or {"value": it}
                value = json.loads(item.value_json)
                wrapped = isinstance(value, dict) and set(value) == {"value"}
                config[item.key] = value["value"] if wrapped else value
        if record.HasField("history"):
            items = record.history.item
            rows.append({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items})
    return config, rows


def test_an_offline_run_logs_its_config_rows_episodes_and_evaluations(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no netrc: mode auto is offline
    args = [*ARGS, "--runs-dir", str(tmp_path), "--name", "w", "--wandb", "tapd-tests"]
    assert train_command.main(args) == 0
    run = tmp_path / "w"
    config, rows = _records(run)
    assert config["method"] == "a2c" and config["tasks"] == ["MinAtar/Breakout"]
    logged = {k: v for row in rows for k, v in row.items()}
    train = read_csv(run / "train_progress.csv")
    last = train[-1]
    # each training row under <phase>/<task>/<metric> at its env step
    assert logged["progress/MinAtar/Breakout/entropy"] == pytest.approx(float(last["entropy"]))
    steps = [row["_step"] for row in rows if "progress/MinAtar/Breakout/entropy" in row]
    assert steps == [int(r["env_step"]) for r in train]
    (result,) = read_csv(run / "results.csv")
    name = f"eval/{result['network']}/{result['eval_task']}/score"
    assert logged[name] == pytest.approx(float(result["score"]))
    assert any("progress/MinAtar/Breakout/episode_score" in row for row in rows)


@pytest.mark.parametrize("where", ["init", "log"])
def test_a_failing_wandb_never_fails_the_run(tmp_path, monkeypatch, capsys, where):
    def broken(*args, **kwargs):
        raise ConnectionError("no network here")

    if where == "init":
        monkeypatch.setattr(wandb, "init", broken)
    else:
        real_init = wandb.init

        def init(*args, **kwargs):
            run = real_init(*args, **kwargs)
            monkeypatch.setattr(run, "log", broken)
            return run

        monkeypatch.setattr(wandb, "init", init)
    args = [
        *ARGS,
        "--runs-dir",
        str(tmp_path),
        "--name",
        "w",
        "--wandb",
        "tapd-tests",
        "--wandb-mode",
        "offline",
    ]
    assert train_command.main(args) == 0
    warnings = [ln for ln in capsys.readouterr().err.splitlines() if "W&B" in ln]
    assert len(warnings) == 1 and "no network here" in warnings[0], warnings
    assert read_csv(tmp_path / "w" / "results.csv")  # the run went to its end


def test_mode_auto_is_online_only_with_an_api_key(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    assert not wandb_sink.has_api_key()
    (tmp_path / ".netrc").write_text("machine api.wandb.ai login user password k\n")
    (tmp_path / ".netrc").chmod(0o600)
    assert wandb_sink.has_api_key()
    assert wandb_sink.run_id(tmp_path / "a") == wandb_sink.run_id(tmp_path / "a")
    assert wandb_sink.run_id(tmp_path / "a") != wandb_sink.run_id(tmp_path / "b" / "a")
