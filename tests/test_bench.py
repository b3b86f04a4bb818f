"""bin/bench end to end on a few hundred steps: its table, its JSON, its median, its errors."""

import json

import numpy as np
import pytest

from tapd_jax.commands import bench
from tapd_jax.tools import bench_setup, measure


def test_bench_reports_median_of_runs_and_ratio(tmp_path, capsys, monkeypatch):
    out = tmp_path / "bench.json"
    # XLA's count is tested by hand below; here a made-up count, to check the rate made of it
    monkeypatch.setattr(
        measure, "flops_per_env_step", lambda cfg, game, *, laterals: {"total": 4.0e6}
    )
    assert (
        bench.main(
            [
                "--game",
                "MinAtar/Breakout",
                "--steps",
                "640",
                "--only",
                "emulator,progress,fisher",
                "--repeats",
                "2",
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
    assert res["fisher"]["samples"] == 3200  # the paper's 100 batches of 32
    assert 0 < data["peak_rss_gib"] < 24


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
    from tapd_jax.tools import torch_baseline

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
    from tapd_jax.tools import (
        fused_reference,
    )  # --reference: the fused loop, against the loop without laterals

    fused_sps = iter([700.0, 2000.0, 1500.0])
    monkeypatch.setattr(fused_reference, "env_steps_per_s", lambda game, steps: next(fused_sps))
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


def test_torch_baseline_runs_a2c_on_minatar():
    pytest.importorskip("torch")
    from tapd_jax.tools import torch_baseline

    cfg = bench_setup.bench_config("MinAtar/SpaceInvaders")
    assert torch_baseline.run(cfg, "MinAtar/SpaceInvaders", 640, laterals=True) > 0


def test_flops_per_env_step_of_the_minatar_column_by_hand():
    """A plain MinAtar column's forward is 406,400 multiply-adds a frame (conv 3x3 10->16 on 8x8:
    92,160; conv 3x3 16->32 on 6x6: 165,888; dense 1152->128: 147,456; actor and critic 128->7: 896),
    so 0.813 MFLOP. Progress without laterals acts with one forward a frame and updates with a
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
    """`fused_reference` bounds bench's progress speed only if it computes the same network: its
    forward equals `networks.Column`'s from the same parameters; and its fused cycles move them."""
    import jax
    import jax.numpy as jnp

    from tapd_jax.core.state import make_column, new_column_state
    from tapd_jax.envs.games import MINATAR_SPEC
    from tapd_jax.tools import fused_reference

    cfg = bench_setup.bench_config("MinAtar/Breakout")
    params = new_column_state(cfg, MINATAR_SPEC, jax.random.PRNGKey(3), adaptors=False).params
    frames = jax.random.bernoulli(jax.random.PRNGKey(4), 0.2, (16, *MINATAR_SPEC.obs_shape))
    logits, values = fused_reference.forward(params, frames)
    want_logits, want_values, _ = make_column(cfg, MINATAR_SPEC, lateral_columns=0).apply(
        params, frames
    )
    np.testing.assert_allclose(logits, want_logits, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, want_values, rtol=1e-5, atol=1e-6)
    init, run, per_cycle = fused_reference.make_cycles("MinAtar/Breakout", 2)
    start = init(0)
    after = run(start)
    assert per_cycle == 320
    moved = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), start[0], after[0])
    assert all(jax.tree.leaves(moved)) and all(
        np.isfinite(x).all() for x in jax.tree.leaves(after[0])
    )
