"""A sweep's grid: methods x seeds x each --set key's values over one config file (the tasks in
one order, or an order a seed from a balanced Latin square), every point's config checked before
anything runs, and the check that a rerun is the same sweep."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path
from typing import Any

from tapd_jax.envs.games import run_spec
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import SWEEP_METHODS, phase_env_steps, run_tasks

ORDERS = ("fixed", "latin")  # --orders: the config's task order for every seed, or a Latin square's

GRID_KEYS = (
    "method",
    "variation",
    "agnostic_phase",
    "seed",
)  # set by the grid's axes, not by --set


class GridError(ValueError):
    """A bad grid: one line, exit status 2, nothing written."""


@dataclasses.dataclass(frozen=True)
class Point:
    name: str  # the run directory's name
    method: str  # a key of SWEEP_METHODS
    seed: int
    overrides: dict[
        str, Any
    ]  # config keys over the sweep's config file (method, seed and --set values)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "method": self.method,
            "seed": self.seed,
            "overrides": self.overrides,
        }


def parse_grid(
    config_path: str | None,
    methods: str,
    seeds: str,
    sets: list[str],
    *,
    paper_literal: bool = False,
    orders: str = "fixed",
) -> list[Point]:
    """Every point of methods x seeds x (each --set key's values), its config checked; raises
    GridError. `paper_literal`: config.PAPER_LITERAL under every point's --set values. `orders`
    "latin": the i-th seed's runs, every method's, take the tasks in row i mod n of
    `latin_square(n)` (n tasks), so that a number of seeds a multiple of n puts each task in each
    position equally often."""
    names = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in names if m not in SWEEP_METHODS]
    if unknown:
        raise GridError(f"unknown method {unknown[0]!r} (one of {', '.join(SWEEP_METHODS)})")
    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        raise GridError(f"--seeds: expected comma-separated integers, got {seeds!r}") from None
    axes = _set_axes(sets)
    if not names or not seed_list:
        raise GridError("empty grid: give at least one method (--methods) and one seed (--seeds)")
    if orders not in ORDERS:
        raise GridError(f"--orders: expected {' or '.join(ORDERS)}, got {orders!r}")
    if orders == "latin" and any(k == "tasks" for _, k in axes):
        raise GridError("--orders latin orders the config's tasks: give no --set tasks=...")
    order_of = _seed_orders(config_path, seed_list) if orders == "latin" else {}
    strays = sorted({m for m, _ in axes if m is not None} - set(names))
    if strays:
        raise GridError(f"--set {strays[0]}:...: {strays[0]!r} is not a method of this sweep")
    points = []
    # seed-major: the first seed of every method comes first (a sweep cut short: whole comparisons)
    for seed, method in itertools.product(seed_list, names):
        mine = _method_axes(axes, method)
        keys = sorted(mine)
        for values in itertools.product(*(mine[k] for k in keys)):
            chosen = dict(zip(keys, values, strict=True))
            chosen |= {"tasks": order_of[seed]} if seed in order_of else {}
            varying = {k for k in keys if len(mine[k]) > 1}
            points.append(_point(config_path, method, seed, chosen, varying, paper_literal))
    if len({p.name for p in points}) != len(points):
        raise GridError("the grid names two points alike (a method or seed given twice)")
    return points


def latin_square(n: int) -> list[list[int]]:
    """n orders of range(n), each index once in every position. For even n a Williams square: each
    index also follows every other exactly once (first-order carryover balanced); for odd n the
    cyclic square (positions balanced only)."""
    if n % 2:
        first = list(range(n))
    else:  # 0, 1, n-1, 2, n-2, ...
        first = [0] + [(k + 1) // 2 if k % 2 else n - k // 2 for k in range(1, n)]
    return [[(x + i) % n for x in first] for i in range(n)]


def _seed_orders(config_path: str | None, seeds: list[int]) -> dict[int, list[str]]:
    """seed -> the tasks in its Latin-square row (the seeds' i-th takes row i mod n)."""
    try:
        tasks = list(config_lib.load(config_path).tasks)
    except config_lib.ConfigError as e:
        raise GridError(str(e)) from None
    rows = latin_square(len(tasks))
    return {s: [tasks[j] for j in rows[i % len(rows)]] for i, s in enumerate(seeds)}


def _method_axes(axes: dict[tuple[str | None, str], list[Any]], method: str) -> dict[str, list]:
    """The axes that apply to `method`: the plain --set keys, each replaced by the method's own
    (METHOD:KEY=VALUE) where it has one."""
    mine = {k: v for (m, k), v in axes.items() if m is None}
    mine.update({k: v for (m, k), v in axes.items() if m == method})
    return mine


def _point(
    config_path, method: str, seed: int, chosen: dict, varying: set[str], paper_literal: bool
) -> Point:
    """The grid point of `method` at `seed` with the axes' values `chosen`, its config checked; its
    name carries the `varying` axes (those with several values for its method)."""
    suffix = "".join(f"_{k}={_slug(v)}" for k, v in chosen.items() if k in varying)
    overrides = {
        **(config_lib.PAPER_LITERAL if paper_literal else {}),
        **SWEEP_METHODS[method],
        "seed": seed,
        **chosen,
    }
    point = Point(f"{method}_s{seed}{suffix}", method, seed, overrides)
    try:
        run_spec(run_tasks(config_lib.load(config_path, overrides)))
    except (config_lib.ConfigError, ValueError) as e:
        raise GridError(f"point {point.name}: {e}") from None
    return point


def _set_axes(sets: list[str]) -> dict[tuple[str | None, str], list[Any]]:
    """--set [METHOD:]KEY=VALUE items -> (method or None for all, key) -> its values (a key given
    twice is an axis of the grid; METHOD: sets it for that method's points only)."""
    axes: dict[tuple[str | None, str], list[Any]] = {}
    for item in sets:
        key, sep, text = item.partition("=")
        method, colon, bare = key.partition(":")
        method, key = (method.strip(), bare) if colon else (None, key)
        key = key.strip().replace("-", "_")
        if not sep:
            raise GridError(f"--set {item!r}: expected KEY=VALUE")
        if key in config_lib.MOVED_TO_DESIGN:
            raise GridError(
                f"--set {item!r}: '{key}' is a report's, not a run's: give a design file "
                "(configs/designs/) as --design"
            )
        if key not in config_lib.FIELDS:
            raise GridError(f"--set {item!r}: '{key}' is not a config key")
        if key in GRID_KEYS:
            raise GridError(f"--set {item!r}: '{key}' is an axis of the grid (--methods, --seeds)")
        try:
            value = config_lib.parse_cli_value(key, text)
        except config_lib.ConfigError as e:
            raise GridError(str(e)) from None
        axes.setdefault((method, key), []).append(value)
    return axes


def _slug(value: Any) -> str:
    if isinstance(value, dict):  # a mapping key (game -> number): game=number,...
        whole = lambda v: int(v) if isinstance(v, float) and v.is_integer() else v  # noqa: E731
        text = ",".join(f"{k}={whole(v)}" for k, v in value.items())
    else:
        text = ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
    return text.replace("/", "-").replace(" ", "")


def scheduled_env_steps(cfg: Config) -> int:
    """The env steps a finished run has taken."""
    return sum(phase_env_steps(cfg))


def check_sweep_dir(sweep_dir: Path, grid: dict[str, Any]) -> None:
    """A rerun must be the same sweep: the same config text and points, and (so that runs not yet
    started are not made under other defaults than the ones before them) the same full configs."""
    if (sweep_dir / "sweep.json").exists():
        old = json.loads((sweep_dir / "sweep.json").read_text())

        def by_name(points):
            return {p["name"]: p for p in points or []}

        if old.get("config") != grid["config"] or by_name(old.get("points")) != by_name(
            grid["points"]
        ):
            raise GridError(
                f"{sweep_dir} holds a different sweep (another config or grid); "
                "give a new --sweep-dir"
            )
        if "configs" in old:
            for name, cfg in grid["configs"].items():
                changed = sorted(
                    k
                    for k in set(cfg) | set(old["configs"].get(name, {}))
                    if cfg.get(k) != old["configs"].get(name, {}).get(k)
                )
                if changed:
                    raise GridError(
                        f"{sweep_dir}: the code's defaults changed since the sweep began ({name}: "
                        f"{', '.join(changed)}); give them with --set, or a new --sweep-dir"
                    )
        elif any(
            not (sweep_dir / "runs" / p["name"] / "config.yaml").exists() for p in grid["points"]
        ):
            raise GridError(
                f"{sweep_dir} was made before sweeps recorded their runs' full configs, and some "
                "of its runs have not started: they would take this code's defaults; finish it "
                "with the code that began it, or give a new --sweep-dir"
            )
    elif sweep_dir.exists() and not sweep_dir.is_dir():
        raise GridError(f"{sweep_dir} is a file, not a sweep directory")
    elif sweep_dir.exists() and any(sweep_dir.iterdir()):
        raise GridError(f"{sweep_dir} exists and is not a sweep directory")
