"""bin/bench end to end on a few hundred steps: its table, its JSON, its median, its errors."""

import json

import numpy as np
import pytest
from helpers import TINY

from tapd_jax.bench import bench_setup, measure
from tapd_jax.commands import bench
from tapd_jax.experiment.config import Config
from tapd_jax.training.settings import hyperparams


def test_bench_reports_median_of_runs_and_ratio(tmp_path, capsys, monkeypatch):
    out = tmp_path / "bench.json"
    # XLA's count is tested by hand below; here a made-up count, to check the rate made of it
    monkeypatch.setattr(
        measure, "flops_per_env_step", lambda cfg, game, *, laterals: {"total": 4.0e6}
    )
    assert (
        bench.main(
            [
                "--config",  # its first task, MinAtar/Breakout, at its 8 envs x 5 steps
                str(TINY),
                "--steps",
                "640",
                "--only",
                "emulator,progress,fisher",
                "--repeats",
                "2",
                "--no-unfused",  # the unfused loop's timing and ratios: the test below
                "--json",
                str(out),
            ]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert "median of 2 runs" in table and "peak memory" in table
    data = json.loads(out.read_text())
    res = data["results"]
    assert set(res) == {"emulator", "progress", "fisher"} and data["repeats"] == 2
    assert (data["game"], data["num_processes"], data["num_steps"]) == ("MinAtar/Breakout", 8, 5)
    for name, key in (
        ("emulator", "env_steps_per_s"),
        ("progress", "env_steps_per_s"),
        ("fisher", "seconds"),
    ):
        assert len(res[name]["runs"]) == 2 and all(v > 0 for v in res[name]["runs"])
        assert res[name][key] == np.median(res[name]["runs"])
    assert (
        res["progress"]["ratio_to_emulator"]
        == res["progress"]["env_steps_per_s"] / res["emulator"]["env_steps_per_s"]
    )
    assert res["progress"]["mflop_per_env_step"] == 4.0
    assert res["progress"]["gflop_per_s"] == pytest.approx(
        4.0e-3 * res["progress"]["env_steps_per_s"]
    )
    assert "gflop_per_s" not in res["emulator"]
    assert res["fisher"]["samples"] == 64  # the tiny config's 2 batches of 32
    assert 0 < data["peak_rss_gib"] < 24


def test_bench_times_a_configs_shape_by_default_minatars():
    """A MinAtar game at configs/minatar.yaml's 16 x 20 and learner unless --config says
    otherwise; an Atari game at the paper's; the game is the config's one task."""
    minatar = bench_setup.bench_config("MinAtar/SpaceInvaders")
    assert (minatar.num_processes, minatar.num_steps, minatar.lr) == (16, 20, 0.002)
    assert minatar.tasks == minatar.agnostic_tasks == ("MinAtar/SpaceInvaders",)
    assert bench_setup.bench_config("Pong") == Config()
    tiny = bench_setup.bench_config("MinAtar/Freeway", TINY)
    assert (tiny.num_processes, tiny.num_steps, tiny.tasks) == (8, 5, ("MinAtar/Freeway",))


def test_bench_rejects_bad_arguments(capsys):
    assert bench.main(["--only", "emulator,warp"]) == 2
    assert "unknown measures ['warp']" in capsys.readouterr().err
    assert bench.main(["--repeats", "0"]) == 2
    assert "--repeats must be positive" in capsys.readouterr().err
    assert bench.main(["--game", "Pong", "--torch"]) == 2
    assert "MinAtar games only" in capsys.readouterr().err
    assert bench.main(["--game", "MinAtar/Seaquest", "--reference"]) == 2  # on the host path
    assert "JAX-native MinAtar games only" in capsys.readouterr().err


def test_bench_torch_ratios_are_of_medians_of_the_same_repeats(monkeypatch, capsys):
    """--torch adds the PyTorch loop's two measures to every repeat; each phase's ratio divides the
    medians (made-up timings here, so the ratios are known)."""
    from tapd_jax.bench import torch_baseline

    phases = iter(
        [
            {"progress": 900.0, "progress_laterals": 600.0, "compress": 300.0},
            {"progress": 1200.0, "progress_laterals": 500.0, "compress": 400.0},
            {"progress": 1000.0, "progress_laterals": 700.0, "compress": 350.0},
        ]
    )
    torch_sps = iter([100.0, 50.0, 300.0, 150.0, 200.0, 100.0])  # no laterals, laterals; per repeat
    monkeypatch.setattr(measure, "_timed_phases", lambda cfg, schedule: next(phases))
    monkeypatch.setattr(
        torch_baseline, "run", lambda cfg, game, steps, *, laterals: next(torch_sps)
    )
    monkeypatch.setattr(bench, "_has_torch", lambda: True)
    from tapd_jax.bench import (
        fused_reference,
    )  # --reference: the fused loop, against the loop without laterals

    fused_sps = iter([700.0, 2000.0, 1500.0])
    monkeypatch.setattr(
        fused_reference, "env_steps_per_s", lambda cfg, game, steps: next(fused_sps)
    )
    out = measure.run_bench(
        "MinAtar/Breakout",
        320,
        (
            "progress",
            "progress_laterals",
            "compress",
            *measure.TORCH_MEASURES,
            measure.REFERENCE_MEASURE,
        ),
        bench_setup.bench_config("MinAtar/Breakout"),
        repeats=3,
    )["results"]
    assert (
        out["fused_reference"]["env_steps_per_s"] == 1500.0
        and out["fused_reference"]["ratio_to_torch"] == 1500.0 / 200.0
    )
    assert (
        out["torch_progress"]["env_steps_per_s"] == 200.0
        and out["torch_progress_laterals"]["env_steps_per_s"] == 100.0
    )
    assert out["progress"]["ratio_to_torch"] == 1000.0 / 200.0
    assert out["progress_laterals"]["ratio_to_torch"] == 600.0 / 100.0
    assert out["compress"]["ratio_to_torch"] == 350.0 / 100.0  # against the loop with laterals


def test_bench_unfused_ratios_are_of_medians_of_the_same_repeats(monkeypatch):
    """With unfused, every repeat also times the phases through the unfused loop (the config's
    fused false); "x unfused" divides the medians (the Fisher's: its seconds, the other way
    round), and progress is also given against the fused reference."""
    from tapd_jax.bench import fused_reference

    fused = iter([{"progress": 900.0, "fisher": 1.0}, {"progress": 1100.0, "fisher": 2.0}])
    loop = iter([{"progress": 500.0, "fisher": 4.0}, {"progress": 300.0, "fisher": 2.0}])
    monkeypatch.setattr(
        measure, "_timed_phases", lambda cfg, schedule: next(fused if cfg.fused else loop)
    )
    monkeypatch.setattr(fused_reference, "env_steps_per_s", lambda cfg, game, steps: 2000.0)
    monkeypatch.setattr(measure, "flops_per_env_step", lambda cfg, game, *, laterals: {"total": 1})
    out = measure.run_bench(
        "MinAtar/Breakout",
        320,
        ("progress", "fisher", measure.REFERENCE_MEASURE),
        bench_setup.bench_config("MinAtar/Breakout"),
        repeats=2,
        unfused=True,
    )["results"]
    assert out["progress_unfused"]["runs"] == [500.0, 300.0]
    assert out["progress"]["ratio_to_unfused"] == 1000.0 / 400.0
    assert out["fisher"]["ratio_to_unfused"] == 3.0 / 1.5
    assert out["progress"]["ratio_to_reference"] == 1000.0 / 2000.0


def _jax_params(torch_column) -> dict:
    """A `torch_baseline` column's parameters as `networks.Column`'s tree: conv kernels OIHW ->
    HWIO, linear weights transposed, the hidden layer's inputs from PyTorch's (C, H, W) flattening
    to JAX's (H, W, C); the adaptors, where it has them, as lat0_*."""
    w = {k: v.detach().numpy().copy() for k, v in torch_column.state_dict().items()}

    def conv(name):
        return {"kernel": w[f"{name}.weight"].transpose(2, 3, 1, 0), "bias": w[f"{name}.bias"]}

    def dense(name):
        return {"kernel": w[f"{name}.weight"].T, "bias": w[f"{name}.bias"]}

    hidden = w["hidden.weight"].reshape(128, 32, 6, 6).transpose(2, 3, 1, 0).reshape(-1, 128)
    p = {
        "conv1": conv("conv1"),
        "conv2": conv("conv2"),
        "hidden": {"kernel": hidden, "bias": w["hidden.bias"]},
        "actor": dense("actor"),
        "critic": dense("critic"),
    }
    if torch_column.laterals:
        p |= {
            "lat0_conv1": conv("lat_conv1"),
            "lat0_conv2": conv("lat_conv2"),
            "lat0_hidden": {"Dense_0": dense("lat_hidden.0"), "Dense_1": dense("lat_hidden.2")},
            "lat0_value": dense("lat_value"),
        }
    return {"params": p}


def test_the_torch_baseline_is_the_jax_column_with_and_without_laterals():
    """bench's "x torch" ratios compare like with like only if the PyTorch loop trains the same
    network: from the same parameters its column, and its active column reading a KB through the
    adaptors, give `networks.Column`'s logits and values on the same MinAtar states (its frames
    padded to the Meta-Environment's 10 channels as `minatar_frames` pads them)."""
    torch = pytest.importorskip("torch")
    import jax

    from tapd_jax.bench import torch_baseline
    from tapd_jax.core.networks import column_forward, init_column
    from tapd_jax.core.state import make_column
    from tapd_jax.envs.games import MINATAR_SPEC
    from tapd_jax.envs.minatar import minatar_frames

    _, TorchColumn = torch_baseline._modules()
    torch.manual_seed(0)
    active, kb = TorchColumn(10, 6, True), TorchColumn(10, 6, False)
    cfg = bench_setup.bench_config("MinAtar/Breakout")
    column = make_column(hyperparams(cfg).network, MINATAR_SPEC)
    kb_column = make_column(hyperparams(cfg).network, MINATAR_SPEC, lateral_columns=0)
    active_params, kb_params = _jax_params(active), _jax_params(kb)
    obs = np.zeros((1, *MINATAR_SPEC.obs_shape), bool)
    for got, jax_column in ((active_params, column), (kb_params, kb_column)):
        want = jax.eval_shape(lambda key, c=jax_column: init_column(c, key, obs), jax.random.key(0))
        assert jax.tree.map(np.shape, got) == jax.tree.map(np.shape, want)  # the same parameters
    states = np.random.default_rng(0).random((32, 10, 10, 4)) < 0.3  # Breakout's 4 channels
    x = torch_baseline._frames(states, torch)
    frames = minatar_frames(states)
    np.testing.assert_array_equal(x.numpy(), frames)
    with torch.no_grad():
        kb_logits, kb_values, kb_acts = kb(x)
        logits, values, _ = active(x, kb_acts)
        alone = active(x)[1]  # the same column not reading the KB
    want_kb = jax.jit(kb_column.apply)(kb_params, frames)
    want = jax.jit(column_forward, static_argnums=(0, 4))(
        column, active_params, kb_params, frames, True
    )
    for got, wanted in ((kb_logits, want_kb[0]), (kb_values, want_kb[1])):
        np.testing.assert_allclose(got.numpy(), wanted, rtol=1e-4, atol=1e-5)
    for got, wanted in ((logits, want[0]), (values, want[1])):
        np.testing.assert_allclose(got.numpy(), wanted, rtol=1e-4, atol=1e-5)
    assert np.abs(values.numpy() - alone.numpy()).mean() > 1e-3  # the adaptors add into it


def test_the_torch_baseline_loop_takes_the_jax_a2c_step(monkeypatch):
    """`torch_baseline.run` on MinAtar, spied: its first two updates, from its own parameters and
    on the rollouts it collected (frames, actions, sign-clipped rewards, episode ends), move its
    parameters where the learner's A2C update (`steps.make_a2c_steps`, laterals on, the frozen KB
    read through the adaptors, clipped RMSprop) moves them."""
    torch = pytest.importorskip("torch")
    import jax
    import jax.numpy as jnp

    from tapd_jax.bench import torch_baseline
    from tapd_jax.core.batch import Rollout
    from tapd_jax.core.state import TrainState, make_column, make_optimizer
    from tapd_jax.core.steps import make_a2c_steps
    from tapd_jax.envs.games import MINATAR_SPEC

    real_modules, real_vector_env = torch_baseline._modules, torch_baseline._vector_env
    columns, forwards, env_steps = [], [], []

    def spied_modules():
        torch_, Column = real_modules()

        class Spied(Column):
            def __init__(self, *args):
                super().__init__(*args)
                columns.append(self)

            def forward(self, x, kb=None):  # the active column's forward with gradients: an update
                if torch.is_grad_enabled() and self.laterals:
                    forwards.append((x.numpy().copy(), _jax_params(self)))
                return super().forward(x, kb)

        return torch_, Spied

    class Recorded:
        def __init__(self, env):
            self.env = env

        def __getattr__(self, name):
            return getattr(self.env, name)

        def step(self, actions):
            out = self.env.step(actions)
            env_steps.append((np.array(actions), *out[1:4]))
            return out

    monkeypatch.setattr(torch_baseline, "_modules", spied_modules)
    monkeypatch.setattr(torch_baseline, "_vector_env", lambda *a: Recorded(real_vector_env(*a)))
    cfg = bench_setup.bench_config("MinAtar/Breakout")
    n, t_len = cfg.num_processes, cfg.num_steps
    assert torch_baseline.run(cfg, "MinAtar/Breakout", n * t_len, laterals=True) > 0
    assert len(forwards) == 3 and len(env_steps) == 3 * t_len  # 2 warm-up updates, 1 timed
    (kb,) = [c for c in columns if not c.laterals]
    kb_params = _jax_params(kb)

    a2c = make_a2c_steps(make_column(hyperparams(cfg).network, MINATAR_SPEC), hyperparams(cfg))
    params = forwards[0][1]  # the PyTorch column's initial parameters
    state = TrainState(
        params=params,
        opt_state=make_optimizer(hyperparams(cfg).optimiser).init(params),
        step=jnp.zeros((), jnp.int32),
    )
    for u in range(2):  # update u read forwards[u]; forwards[u + 1] holds the parameters it left
        actions, rewards, terminated, truncated = map(
            np.stack, zip(*env_steps[u * t_len : (u + 1) * t_len], strict=True)
        )
        assert not truncated.any()  # a cut episode: the PyTorch loop would not bootstrap it
        batch = Rollout(
            obs=forwards[u][0].reshape(t_len + 1, n, *MINATAR_SPEC.obs_shape),
            actions=actions.astype(np.int32),
            rewards=np.sign(rewards).astype(np.float32),
            terminals=terminated,
            truncations=truncated,
            truncation_values=np.zeros((t_len, n), np.float32),
            resets=terminated,
        )
        state, _ = a2c.update(state, kb_params, batch, laterals=True)
        torch_after = jax.tree.leaves(forwards[u + 1][1])
        for before, got, want in zip(
            jax.tree.leaves(forwards[u][1]), torch_after, jax.tree.leaves(state.params), strict=True
        ):
            assert not np.array_equal(got, before)  # every parameter moves
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=2e-6)


def test_flops_per_env_step_of_the_minatar_column_by_hand():
    """A plain MinAtar column's forward is 406,400 multiply-adds a frame (conv 3x3 10->16 on 8x8:
    92,160; conv 3x3 16->32 on 6x6: 165,888; dense 1152->128: 147,456; actor and critic 128->7:
    896), so 0.813 MFLOP. Progress without laterals acts with one forward a frame and updates with a
    forward and a backward (about twice a forward, less conv1's unneeded input gradient) on
    T+1 frames a T-step rollout; with laterals acting adds the KB's forward and the adaptors."""
    cfg = bench_setup.bench_config("MinAtar/Breakout")
    forward = 2 * 406_400
    plain = measure.flops_per_env_step(cfg, "MinAtar/Breakout", laterals=False)
    assert forward <= plain["act"] < 1.1 * forward  # the forward and the sampling
    assert 2.6 * forward < plain["update"] < 3.6 * forward
    lat = measure.flops_per_env_step(cfg, "MinAtar/Breakout", laterals=True)
    assert 2 * forward < lat["act"] < 2.6 * forward
    assert lat["total"] == lat["act"] + lat["update"] and lat["total"] > plain["total"]


def test_the_fused_reference_is_the_minatar_column_and_learns_in_its_loop():
    """`fused_reference` bounds bench's progress speed only if it computes what the learner does:
    its forward equals `networks.Column`'s from the same parameters; and its fused cycles are the
    learner's A2C: the learner's own rollout (`rollout.DeviceCollector`) and update
    (`steps.make_a2c_steps`), from the same parameters, env state and key, end two cycles at the
    same parameters and optimiser state; and each update steps down the A2C loss of its rollout."""
    import jax
    import jax.numpy as jnp

    from tapd_jax.bench import fused_reference
    from tapd_jax.core.state import TrainState, make_column, new_column_state
    from tapd_jax.core.steps import make_a2c_steps
    from tapd_jax.envs.games import MINATAR_SPEC
    from tapd_jax.envs.gymnax import JaxMinAtar
    from tapd_jax.training.rollout import DeviceCollector

    cfg = bench_setup.bench_config("MinAtar/Breakout")
    params = new_column_state(
        hyperparams(cfg), MINATAR_SPEC, jax.random.PRNGKey(3), adaptors=False
    ).params
    frames = jax.random.bernoulli(jax.random.PRNGKey(4), 0.2, (16, *MINATAR_SPEC.obs_shape))
    logits, values = fused_reference.forward(params, frames)
    column = make_column(hyperparams(cfg).network, MINATAR_SPEC, lateral_columns=0)
    want_logits, want_values, _ = column.apply(params, frames)
    np.testing.assert_allclose(logits, want_logits, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, want_values, rtol=1e-5, atol=1e-6)
    init, run, per_cycle = fused_reference.make_cycles(cfg, "MinAtar/Breakout", 2)
    assert per_cycle == cfg.num_processes * cfg.num_steps == 320
    start = init(0)
    params, opt_state, env_state, obs, key = start
    fused_params, fused_opt_state, *_ = run(start)

    a2c = make_a2c_steps(column, hyperparams(cfg))

    def act(carry, obs):  # the learner's sampling; the carry holds the parameters and the key
        params, key = carry
        actions, _, key = a2c.act(params, None, obs, key, laterals=False)
        return actions, (params, key), None

    def value(carry, obs):
        return a2c.value(carry[0], None, obs, laterals=False)

    env = JaxMinAtar(
        "MinAtar/Breakout",
        cfg.num_processes,
        sticky_action_prob=cfg.sticky_action_prob,
        max_episode_steps=cfg.max_episode_frames,
    )
    collector = DeviceCollector(env, 0, cfg.num_steps, clip_rewards=cfg.clip_rewards)
    collector.state, collector.obs = env_state, obs
    state = TrainState(params=params, opt_state=opt_state, step=jnp.zeros((), jnp.int32))
    for _ in range(2):
        (_, key), batch, _ = collector.collect(act, value, (state.params, key))
        updated, metrics = a2c.update(state, None, batch, laterals=False)

        def loss_at(params, state=state, batch=batch):  # the rollout's A2C loss at `params`
            update = a2c.update(state.replace(params=params), None, batch, laterals=False)
            return float(update[1]["loss"])

        # the step is a descent direction of that loss (a whole RMSprop step can overshoot it)
        step = jax.tree.map(jnp.subtract, updated.params, state.params)
        nearby = jax.tree.map(lambda p, d: p + 0.01 * d, state.params, step)
        assert loss_at(nearby) < float(metrics["loss"])
        state = updated
    for got, want in zip(
        jax.tree.leaves((fused_params, fused_opt_state)),
        jax.tree.leaves((state.params, state.opt_state)),
        strict=True,
    ):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
