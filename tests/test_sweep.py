"""bin/sweep: the grid's checks, and sweeps through Ray: a local instance whose driver is killed,
then the same command given again; a cluster of two nodes, one of them killed."""

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import PC, assert_every_phase_once, make_run, read_csv

from tapd_jax.commands import sweep
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.methods import phase_env_steps
from tapd_jax.training import checkpoint as ckpt

ROOT = Path(__file__).resolve().parent.parent
TINY = str(ROOT / "tests" / "minatar_tiny.yaml")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--methods", "tapd-v1,zork"], "unknown method 'zork'"),
        (["--set", "learning_rate=0.1"], "'learning_rate' is not a config key"),
        (["--set", "seed=3"], "'seed' is an axis of the grid"),
        (["--methods", ""], "empty grid"),
        (["--seeds", ","], "empty grid"),
        (["--seeds", "a,b"], "expected comma-separated integers"),
        (["--set", "lr=-1"], "must be positive"),
        (["--methods", "a2c", "--set", "finetune:lr=1e-3"], "'finetune' is not a method of this"),
    ],
)
def test_bad_grids_one_line_exit_2_nothing_written(tmp_path, capsys, args, message):
    out = tmp_path / "sweep"
    assert sweep.main(["--config", TINY, "--sweep-dir", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith("bin/sweep: error:")
    assert not out.exists()


def test_a_sweep_dir_that_is_a_file_is_one_line_exit_2_untouched(tmp_path, capsys):
    out = tmp_path / "notes.txt"
    out.write_text("mine\n")
    assert sweep.main(["--config", TINY, "--sweep-dir", str(out), "--methods", "a2c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"bin/sweep: error: {out} is a file, not a sweep directory"
    assert out.read_text() == "mine\n" and sorted(tmp_path.iterdir()) == [out]


def test_grid_points_and_names():
    points = sweep.parse_grid(
        TINY, "tapd-v2,online-ewc", "0,1", ["lr=1e-3", "lr=2e-3", "num_visits=1"]
    )
    assert [p.name for p in points] == [
        f"{m}_s{s}_lr={lr}"
        for s in (0, 1)
        for m in ("tapd-v2", "online-ewc")
        for lr in ("0.001", "0.002")
    ]  # seed-major: whole comparisons first
    assert points[0].overrides == {
        "method": "tapd",
        "variation": 2,
        "seed": 0,
        "lr": 1e-3,
        "num_visits": 1,
    }
    budgets = [
        "task_env_steps_progress=MinAtar/Breakout=400",
        "task_env_steps_progress=MinAtar/Breakout=800,MinAtar/SpaceInvaders=1200",
    ]
    names = [p.name for p in sweep.parse_grid(TINY, "a2c", "0", budgets)]
    assert names == [  # a mapping axis: game=number,... (whole numbers without a decimal point)
        "a2c_s0_task_env_steps_progress=MinAtar-Breakout=400",
        "a2c_s0_task_env_steps_progress=MinAtar-Breakout=800,MinAtar-SpaceInvaders=1200",
    ]


def test_a_setting_for_one_method_replaces_the_common_one_there_only():
    points = sweep.parse_grid(
        TINY,
        "finetune,online-ewc",
        "0",
        ["ewc_lambda=200", "online-ewc:ewc_lambda=20", "online-ewc:lr=1e-3", "online-ewc:lr=2e-3"],
    )
    got = [(p.name, p.overrides["ewc_lambda"], p.overrides.get("lr")) for p in points]
    assert got == [
        ("finetune_s0", 200.0, None),  # its name carries no axis: it has one value of each
        ("online-ewc_s0_lr=0.001", 20.0, 1e-3),
        ("online-ewc_s0_lr=0.002", 20.0, 2e-3),
    ]


def test_paper_literal_points_and_a_rerun_under_changed_defaults(tmp_path, capsys):
    (point,) = sweep.parse_grid(
        TINY, "tapd-v1", "0", ["intrinsic_reward_norm=return_std"], paper_literal=True
    )
    assert point.overrides == {
        **config_lib.PAPER_LITERAL,
        "method": "tapd",
        "variation": 1,
        "seed": 0,
        "intrinsic_reward_norm": "return_std",
    }  # --set over --paper-literal
    # a sweep directory whose recorded configs differ from what today's defaults make of its grid
    out = tmp_path / "sweep"
    grid = {
        "config": Path(TINY).read_text(),
        "points": [point.to_dict()],
        "configs": {
            point.name: {
                **config_lib.load(TINY, point.overrides).to_dict(),
                "value_adaptor_init": "x",
            }
        },
    }
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps(grid))
    args = [
        "--methods",
        "tapd-v1",
        "--seeds",
        "0",
        "--paper-literal",
        "--set",
        "intrinsic_reward_norm=return_std",
    ]
    assert sweep.main(["--config", TINY, "--sweep-dir", str(out), *args]) == 2
    assert (
        "defaults changed since the sweep began (tapd-v1_s0: value_adaptor_init)"
        in capsys.readouterr().err
    )
    # one from before configs were recorded, with a run not yet started: refused too
    (out / "sweep.json").write_text(json.dumps({k: v for k, v in grid.items() if k != "configs"}))
    assert sweep.main(["--config", TINY, "--sweep-dir", str(out), *args]) == 2
    assert "some of its runs have not started" in capsys.readouterr().err


def _phase_rows(run):
    return read_csv(run / "phases.csv")


# ---- through a real local Ray instance: a killed driver ----

_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_sweep_left_running():
    yield
    while _STARTED:  # a failed test must not leave a sweep (and its Ray instance) training
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=60)


def _sweep(out, *extra, **kw):
    cmd = [
        sys.executable,
        str(ROOT / "bin" / "sweep"),
        "--config",
        TINY,
        "--sweep-dir",
        str(out),
        "--no-progress",
        "--num-cpus",
        "2",
        *extra,
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, **kw
    )
    _STARTED.append(proc)
    return proc


def _wait_for(predicate, timeout):
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def _kept_from_before_the_kill(run, before, from_env_step):
    """The rows of phases.csv up to the checkpoint the run resumed from are the first attempt's own
    (wall times and all): a run restarted from scratch would have written them anew."""
    kept = [r for r in before if int(r["env_step"]) <= from_env_step]
    assert kept and _phase_rows(run)[: len(kept)] == kept


def _past_first_phase(run):
    """The run has finished its first phase and written that phase's end checkpoint, and is not
    done."""
    if not (run / "phases.csv").exists() or not _phase_rows(run):
        return False
    state, step = sweep.run_state(run)
    return state == "partial" and step >= int(_phase_rows(run)[0]["env_step"])


@pytest.mark.slow
def test_a_killed_driver_then_the_same_command_resumes(tmp_path):
    """The driver (and what it started) SIGKILLed at an exact point of the run, not at a moment:
    the worker holds right after the checkpoint at the end of the run's first phase (the
    checkpointer's fault hook), so nothing is written after it; the same command then resumes
    from that checkpoint, and the rows written before the kill are kept as they were."""
    out = tmp_path / "sweep"
    # --cpus-per-run 2: the worker's XLA keeps its thread pool, so it compiles the programs the
    # every-method file compiled and reads them from the cache (XLA's flags key its entries)
    args = (
        "--methods",
        "finetune",
        "--seeds",
        "0",
        "--set",
        "num_visits=1",
        "--no-report",
        "--cpus-per-run",
        "2",
    )
    (point,) = sweep.parse_grid(TINY, "finetune", "0", ["num_visits=1"])
    first_end = phase_env_steps(config_lib.load(TINY, point.overrides))[0]
    held = {**os.environ, ckpt.HOLD: str(first_end)}
    proc = _sweep(out, *args, start_new_session=True, env=held)
    run = out / "runs" / "finetune_s0"
    assert _wait_for(lambda: sweep.run_state(run) == ("partial", first_end), 240)
    os.killpg(
        proc.pid, signal.SIGKILL
    )  # the driver and what it started (its local Ray instance; the worker exits when orphaned)
    proc.communicate()
    before = _phase_rows(run)
    assert [int(r["phase_index"]) for r in before] == [0], before
    assert sweep.run_state(run) == ("partial", first_end)
    again = _sweep(out, *args)
    text, _ = again.communicate(timeout=600)
    assert again.returncode == 0, text[-3000:]
    assert "os.fork()" not in text  # JAX's warning: the resume read checkpoints before Ray forked
    assert sweep.run_state(run)[0] == "finished"
    attempts = sweep.read_attempts(out, run.name)
    assert [(a["from_state"], int(a["from_env_step"])) for a in attempts] == [
        ("new", 0),
        ("partial", first_end),
    ]
    _kept_from_before_the_kill(run, before, first_end)
    assert_every_phase_once(run)


def test_a_snapshot_copied_back_is_a_sweep_whose_finished_runs_are_kept(tmp_path):
    """bin/snapshot keeps no checkpoints: a run whose (gzipped) phases.csv holds every phase of
    its schedule is finished; one that lacks a phase starts again."""
    import gzip
    import shutil

    from tapd_jax.commands.sweep_runs import run_state

    done = make_run(tmp_path, "pc_s0", "progress-compress", 0, PC)
    assert run_state(done) == ("finished", 0)
    with (done / "phases.csv").open("rb") as f, gzip.open(done / "phases.csv.gz", "wb") as g:
        shutil.copyfileobj(f, g)
    (done / "phases.csv").unlink()
    assert run_state(done)[0] == "finished"  # as the snapshot keeps it
    cut = make_run(tmp_path, "pc_s1", "progress-compress", 1, PC)
    rows = (cut / "phases.csv").read_text().splitlines()
    (cut / "phases.csv").write_text("\n".join(rows[:-1]) + "\n")  # its last phase not done
    assert run_state(cut) == ("new", 0)
    assert run_state(tmp_path / "nothing") == ("new", 0)


def test_a_worker_of_one_core_runs_xla_single_threaded(monkeypatch):
    """A run given one core gets XLA's matmuls on one thread (no contention with the run on the
    other core), added to the flags the driver has; a run given more keeps XLA's thread pool."""
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/nowhere")
    one = sweep._worker_env(sweep._parser().parse_args(["--cpus-per-run", "1"]))
    assert one["XLA_FLAGS"] == "--xla_dump_to=/nowhere --xla_cpu_multi_thread_eigen=false"
    two = sweep._worker_env(sweep._parser().parse_args(["--cpus-per-run", "2"]))
    assert "XLA_FLAGS" not in two
    assert str(ROOT) in two["PYTHONPATH"].split(os.pathsep)


def test_latin_orders_put_each_task_in_each_position_equally_often_at_every_seed(tmp_path):
    """--orders latin: every method of a seed gets the same order; over n seeds each task is in each
    position once, and (n even: a Williams square) each task follows every other once."""
    from tapd_jax.commands.sweep_grid import latin_square

    for n in (2, 3, 4, 5, 6):
        rows = latin_square(n)
        assert all(sorted(r) == list(range(n)) for r in rows)  # orders
        assert all(sorted(col) == list(range(n)) for col in zip(*rows, strict=True))  # positions
        pairs = [(r[j], r[j + 1]) for r in rows for j in range(n - 1)]
        assert n % 2 or len(set(pairs)) == len(pairs) == n * (n - 1)  # every ordered pair once
    four = ["MinAtar/Breakout", "MinAtar/SpaceInvaders", "MinAtar/Asterix", "MinAtar/Seaquest"]
    cfg = tmp_path / "four.yaml"
    cfg.write_text(f"tasks: {four}\n")
    points = sweep.parse_grid(
        str(cfg), "finetune,online-ewc", "3,4,5,6,7,8,9,10", [], orders="latin"
    )
    order = {}
    for p in points:
        assert order.setdefault(p.seed, p.overrides["tasks"]) == p.overrides["tasks"]
    assert order[3] == [four[j] for j in (0, 1, 3, 2)]  # the first seed: the first row
    for position in range(4):
        column = [order[s][position] for s in sorted(order)]
        assert sorted(column) == sorted(four * 2)  # 8 seeds: each task twice in each position
    with pytest.raises(sweep.GridError, match="give no --set tasks"):
        sweep.parse_grid(str(cfg), "finetune", "0", ["tasks=Pong"], orders="latin")


# ---- a cluster of two nodes started by `ray start`, as docs/usage.md's recipe has it ----


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_node(env, *args):
    """One Ray node in the foreground (`--block`): it stops with its processes, none outlives the
    test. Every address is the loopback's."""
    cmd = [str(Path(sys.executable).parent / "ray"), "start", "--block", "--num-cpus", "1"]
    cmd += ["--node-ip-address", "127.0.0.1", "--disable-usage-stats", *args]
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    _STARTED.append(proc)
    return proc


_NODES = """
import json, sys, ray
ray.init(address=sys.argv[1], logging_level="ERROR", _node_ip_address="127.0.0.1")
print(json.dumps({n["NodeID"]: "tapd_head" in n["Resources"] for n in ray.nodes() if n["Alive"]}))
"""


def _alive_nodes(env, address) -> dict[str, bool]:
    """Node id -> whether it is the head, of the cluster's live nodes (a driver of its own)."""
    out = subprocess.run(
        [sys.executable, "-c", _NODES, address],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return json.loads(out.stdout.splitlines()[-1]) if out.returncode == 0 else {}


def _node_of(attempt) -> str:
    return attempt["host"].split(" node ")[1]


@pytest.mark.slow
def test_a_sweep_on_a_two_node_cluster_lands_on_both_and_retries_a_killed_nodes_run(
    tmp_path, capsys
):
    """docs/usage.md's cluster recipe, run: a head and a second node started by `ray start` (one
    CPU each, the second joining by address), then bin/sweep with --address. The two runs go one
    to each node, their run directories on storage both see (here one disk); the second node is
    then SIGKILLed with everything it started (its worker among them), and Ray runs the task again
    on the head, which resumes from the run's newest checkpoint, keeping the rows written before
    the kill. Every attempt has a worker process of its own (the retry waits for the head's one
    CPU: a reused worker would show the other run's pid). The same command again then runs
    nothing, and another grid in the same directory is refused."""
    port = _free_port()
    address = f"127.0.0.1:{port}"
    token = tmp_path / "auth_token"  # Ray's token authentication: every node reads one token
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "JAX_PLATFORMS": "cpu"}
    head_args = ["--head", "--port", str(port), "--include-dashboard", "false"]
    head = _ray_node(env, *head_args, "--resources", '{"tapd_head": 1}')
    assert _wait_for(lambda: len(_alive_nodes(env, address)) == 1, 120)
    second = _ray_node(env, "--address", address)
    assert _wait_for(lambda: len(_alive_nodes(env, address)) == 2, 120)
    is_head = _alive_nodes(env, address)
    out = tmp_path / "sweep"
    grid = ("--methods", "progress-compress,finetune", "--seeds", "0", "--set", "num_visits=1")
    cmd = [sys.executable, str(ROOT / "bin" / "sweep"), "--address", address, "--config", TINY]
    cmd += ["--sweep-dir", str(out), "--no-progress", *grid]
    driver = subprocess.Popen(
        cmd,
        env={**env, "RAY_NODE_IP_ADDRESS": "127.0.0.1"},
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    _STARTED.append(driver)
    names = ("progress-compress_s0", "finetune_s0")
    assert _wait_for(lambda: all(sweep.read_attempts(out, n) for n in names), 300)
    first = {n: _node_of(sweep.read_attempts(out, n)[0]) for n in names}
    assert set(first.values()) == set(is_head), first  # one run on each node
    (victim,) = [n for n in names if not is_head[first[n]]]
    assert _wait_for(lambda: _past_first_phase(out / "runs" / victim), 300)
    os.killpg(second.pid, signal.SIGKILL)  # the node: its `ray start`, raylet and workers
    second.wait()
    before = _phase_rows(out / "runs" / victim)
    text, _ = driver.communicate(timeout=600)
    assert driver.returncode == 0, text[-3000:]
    attempts = sweep.read_attempts(out, victim)
    assert [a["from_state"] for a in attempts] == ["new", "partial"], attempts
    assert is_head[_node_of(attempts[1])], attempts  # retried on the head, from its checkpoint
    assert int(attempts[1]["from_env_step"]) > 0 and "resumed from its checkpoint" in text
    md = (out / "report" / "report.md").read_text()  # the driver's report of the finished sweep
    assert "report:" in text and "| *progress-compress* |" in md and "| *finetune* |" in md
    _kept_from_before_the_kill(out / "runs" / victim, before, int(attempts[1]["from_env_step"]))
    (other,) = [n for n in names if n != victim]
    pids = [a["pid"] for a in attempts + sweep.read_attempts(out, other)]
    assert len(pids) == 3 and len(set(pids)) == 3, pids
    for n in names:
        assert sweep.run_state(out / "runs" / n)[0] == "finished", n
        assert_every_phase_once(out / "runs" / n)
    head.terminate()
    head.wait(timeout=120)

    # the same command again runs nothing; another grid in the same directory is refused
    again = ["--config", TINY, "--sweep-dir", str(out), *grid, "--no-report"]
    assert sweep.main(again) == 0
    assert "nothing to run: all 2 runs" in capsys.readouterr().out
    assert len(sweep.read_attempts(out, victim)) == 2  # no new attempt
    changed = ["--methods", "progress-compress", "--seeds", "0", "--set", "num_visits=1"]
    assert sweep.main(["--config", TINY, "--sweep-dir", str(out), *changed]) == 2
    assert "holds a different sweep" in capsys.readouterr().err
