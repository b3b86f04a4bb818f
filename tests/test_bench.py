"""bin/bench end to end on a few hundred steps: its table, its JSON, its median, its errors."""

import json

import numpy as np

from tapd_jax import bench


def test_bench_reports_median_of_runs_and_ratio(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--game", "MinAtar/Breakout", "--steps", "640", "--only", "emulator,progress,fisher", "--repeats", "2",
                       "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "median of 2 runs" in table and "peak memory" in table
    data = json.loads(out.read_text())
    res = data["results"]
    assert set(res) == {"emulator", "progress", "fisher"} and data["repeats"] == 2
    for name, key in (("emulator", "env_steps_per_s"), ("progress", "env_steps_per_s"), ("fisher", "seconds")):
        assert len(res[name]["runs"]) == 2 and all(v > 0 for v in res[name]["runs"])
        assert res[name][key] == np.median(res[name]["runs"])
    assert res["progress"]["ratio_to_emulator"] == res["progress"]["env_steps_per_s"] / res["emulator"]["env_steps_per_s"]
    assert res["fisher"]["samples"] == 3200  # the paper's 100 batches of 32
    assert 0 < data["peak_rss_gib"] < 24


def test_bench_rejects_bad_arguments(capsys):
    assert bench.main(["--only", "emulator,warp"]) == 2
    assert "unknown measures ['warp']" in capsys.readouterr().err
    assert bench.main(["--repeats", "0"]) == 2
    assert "--repeats must be positive" in capsys.readouterr().err
