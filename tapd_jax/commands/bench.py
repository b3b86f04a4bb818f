"""`bin/bench`: env steps/s of each phase, through the training code itself (the runner, the loop
and the learners of a real run; `tapd_jax/bench/measure.py`), at a config's rollout shape and
learner settings (`--config`; by default the paper's for an Atari game and configs/minatar.yaml,
16 envs x 20 steps, for a MinAtar game: the shape every shipped MinAtar config trains at).

Each measurement runs a short warm-up phase first (compilation), then times one whole phase of
`--steps` env steps, env start included (the wall time phases.csv records). The emulator alone
(random actions, no learner) is the ceiling. `--repeats N` runs every measurement N times in the
same process and reports the median.
Peak memory is the process's peak resident set over all measurements, paper-config networks.
For progress (with and without laterals) it also gives the arithmetic of one env step as XLA
compiles it (MFLOP/step) and the rate the measured speed is (GFLOP/s): a speed target divided by
the measured one, times that rate, is what the target asks of the machine.
On a JAX-native MinAtar game every phase is timed twice in each repeat: fused (log_every updates
a jitted call, how a run trains there) and through the unfused loop (`<measure>_unfused`, one
call a rollout and one an update); "x unfused" is the ratio (`--no-unfused` skips the loop).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from tapd_jax.bench.bench_setup import bench_config
from tapd_jax.bench.measure import MEASURES, REFERENCE_MEASURE, TORCH_MEASURES, run_bench
from tapd_jax.commands.common import Parser, UsageError, run_command
from tapd_jax.envs.games import GAMES, is_jax_native, is_minatar
from tapd_jax.experiment import config as config_lib


def _has_torch() -> bool:
    return importlib.util.find_spec("torch") is not None


def _parser() -> Parser:
    p = Parser(prog="bin/bench", description=__doc__)
    p.add_argument(
        "--config",
        help="the config whose rollout shape and learner settings are timed (default: the "
        "paper's for an Atari game, configs/minatar.yaml for a MinAtar one)",
    )
    p.add_argument(
        "--game",
        choices=list(GAMES),
        help="the game timed (default: the config's first task; Pong without --config)",
    )
    p.add_argument(
        "--steps", type=int, default=20_000, help="env steps per measurement (default 20000)"
    )
    p.add_argument(
        "--only", default=",".join(MEASURES), help=f"comma-separated subset of {','.join(MEASURES)}"
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="runs of every measurement; the median is reported (default 1)",
    )
    p.add_argument(
        "--torch",
        action="store_true",
        help="MinAtar games: also time the PyTorch reference loop "
        "(tapd_jax/bench/torch_baseline.py, needs torch) without and with laterals, in each "
        "repeat, and give each phase's ratio to it",
    )
    p.add_argument(
        "--reference",
        action="store_true",
        help="JAX-native MinAtar games: also time the same A2C fused into one jitted scan of many "
        "cycles (tapd_jax/bench/fused_reference.py, no laterals), in each repeat: the bound of "
        "restructuring the learner",
    )
    p.add_argument(
        "--no-unfused",
        action="store_true",
        help="JAX-native MinAtar games: do not also time the phases through the unfused loop",
    )
    p.add_argument("--json", help="also write the results here")
    return p


def _usage_error(args, only: tuple[str, ...]) -> str | None:
    unknown = set(only) - set(MEASURES) - set(TORCH_MEASURES) - {REFERENCE_MEASURE}
    checks = (
        (unknown, f"unknown measures {sorted(unknown)}"),
        (args.steps <= 0, "--steps must be positive"),
        (args.repeats <= 0, "--repeats must be positive"),
        (not only, "no measures given"),
        (
            args.torch and not is_minatar(args.game),
            "--torch: the PyTorch loop runs MinAtar games only",
        ),
        (args.torch and not _has_torch(), "--torch needs torch: pip install -e '.[torch]'"),
        (
            REFERENCE_MEASURE in only and not is_jax_native(args.game),
            "--reference: the fused reference runs JAX-native MinAtar games only",
        ),
    )
    return next((message for failed, message in checks if failed), None)


def _print_table(args, out: dict) -> None:
    print(
        f"{args.game}, {out['num_processes']} envs x {out['num_steps']} steps, {out['machine']}, "
        f"jax on {out['jax_devices']}"
        + (f", median of {args.repeats} runs" if args.repeats > 1 else "")
    )
    heads = (
        ("env steps/s", 14),
        ("x emulator", 12),
        ("x torch", 10),
        ("x unfused", 11),
        ("x reference", 13),
        ("seconds", 10),
        ("MFLOP/step", 12),
        ("GFLOP/s", 10),
    )
    print(f"{'measure':<26}" + "".join(f"{h:>{w}}" for h, w in heads))
    cells = (
        ("env_steps_per_s", ".0f"),
        ("ratio_to_emulator", ".2f"),
        ("ratio_to_torch", ".2f"),
        ("ratio_to_unfused", ".2f"),
        ("ratio_to_reference", ".2f"),
        ("seconds", ".1f"),
        ("mflop_per_env_step", ".2f"),
        ("gflop_per_s", ".1f"),
    )
    for name, r in out["results"].items():
        row = "".join(
            f"{format(r[k], f) if k in r else '-':>{w}}"
            for (k, f), (_, w) in zip(cells, heads, strict=True)
        )
        print(f"{name:<26}{row}")
    print(f"peak memory {out['peak_rss_gib']:.2f} GiB")


def main(argv: list[str] | None = None) -> int:
    return run_command(_bench, "bin/bench", argv)


def _bench(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    if args.game is None:
        args.game = config_lib.load(args.config).tasks[0] if args.config else "Pong"
    only = (
        tuple(s.strip() for s in args.only.split(",") if s.strip())
        + (tuple(TORCH_MEASURES) if args.torch else ())
        + ((REFERENCE_MEASURE,) if args.reference else ())
    )
    error = _usage_error(args, only)
    if error:
        raise UsageError(error)
    # the compilation cache is on (run_command): warm-up phases compile, the timed ones never do
    cfg = bench_config(args.game, args.config)
    unfused = not args.no_unfused and is_jax_native(args.game) and cfg.minatar_source == "auto"
    out = run_bench(args.game, args.steps, only, cfg, args.repeats, unfused=unfused)
    _print_table(args, out)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0
