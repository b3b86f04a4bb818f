"""What a report asks of its runs: the question set it answers first (analysis.questions) and the
from-scratch reference scores its normalised scores rest on. Both belong to the report, not to the
runs: a design is a small YAML file (configs/designs/) that `bin/sweep --design` copies into its
sweep (design.yaml, kept by bin/snapshot) and `bin/report --design` names.

Runs written before designs existed carry the two keys in their config.yaml; where no design is
given or found, the report reads them there (`LEGACY`), as it did, so their snapshots' reports
rebuild to the byte."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from tapd_jax.analysis.questions import QUESTION_SETS
from tapd_jax.experiment import config as config_lib

if TYPE_CHECKING:
    from tapd_jax.analysis.runs import Run

FILE = "design.yaml"  # a sweep's design, as bin/sweep --design writes it
DEFAULT_QUESTIONS = "two-task"
# the visits a task that a question set asks of its runs (the two-task questions ask any number)
VISITS = {"sequence": 1, "revisits": 3}


class DesignError(ValueError):
    """A design file that cannot be read: one line that names the file and the key."""


@dataclasses.dataclass(frozen=True)
class Design:
    """A report's design: its question set's name and game -> reference score (a game without one
    gets raw scores only). `path` is the file it came from."""

    questions: str = DEFAULT_QUESTIONS
    reference_scores: tuple[tuple[str, float], ...] = ()
    path: Path | None = None

    # how the report words where its references come from
    whose = "the design's"

    def references(self, runs: list[Run], problems: list[str]) -> dict[str, float]:
        refs = dict(self.reference_scores)
        missing = [t for t in _tasks(runs) if t not in refs]
        if missing:
            problems.append(
                f"no reference score for {', '.join(missing)} in the design `{self.path}` (its "
                "reference_scores): no normalised metric there, raw scores only"
            )
        return refs

    def question_set(self, runs: list[Run]) -> str:
        return self.questions


class _Legacy:
    """The design as runs written before design files recorded it: the `questions` and
    `reference_scores` keys of each run's config.yaml (the same in every run, else a line in
    `problems` and the first run's)."""

    whose = "the config's"

    def references(self, runs: list[Run], problems: list[str]) -> dict[str, float]:
        seen: dict[str, dict[float, list[str]]] = {}
        for run in runs:
            for task, ref in legacy_references(run.config).items():
                seen.setdefault(task, {}).setdefault(ref, []).append(run.path.name)
        out = {}
        for task, values in seen.items():
            out[task] = next(iter(values))
            if len(values) > 1:
                which = "; ".join(f"{v:g} ({', '.join(names)})" for v, names in values.items())
                problems.append(
                    f"the runs record different reference scores for {task}: {which}; "
                    f"normalised with {out[task]:g}"
                )
        missing = [t for t in _tasks(runs) if t not in out]
        if missing and runs:
            # the words of every report before design files (their snapshots rebuild to the byte)
            problems.append(
                f"no reference score for {', '.join(missing)} in the runs' configs (config key "
                "reference_scores): no normalised metric there, raw scores only"
            )
        return out

    def question_set(self, runs: list[Run]) -> str:
        kinds = sorted({str(r.config.get("questions", DEFAULT_QUESTIONS)) for r in runs})
        if len(kinds) > 1:
            raise DesignError(
                f"runs of different question sets ({', '.join(kinds)}): compare apart, or give "
                "them one with --design"
            )
        return kinds[0] if kinds else DEFAULT_QUESTIONS


LEGACY = _Legacy()
AnyDesign = Design | _Legacy


def _tasks(runs: list[Run]) -> list[str]:
    return list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))


def legacy_references(config: dict) -> dict[str, float]:
    """game -> reference score of a run's saved config: a mapping, or (older configs) a list in
    the order of the run's tasks."""
    refs = config.get("reference_scores") or {}
    if isinstance(refs, list):
        tasks = config.get("tasks", config_lib.FIELDS["tasks"].default)
        refs = dict(zip(tasks, refs, strict=False))
    return {str(k): float(v) for k, v in refs.items()} if isinstance(refs, dict) else {}


def load(path: str | Path) -> Design:
    """A design file -> its Design; DesignError (one line) for a file that is not one."""
    path = Path(path)
    try:
        values = yaml.safe_load(path.read_text()) or {}
    except OSError as e:
        raise DesignError(f"design file '{path}': {e.strerror}") from None
    except yaml.YAMLError:
        raise DesignError(f"design file '{path}': not valid YAML") from None
    if not isinstance(values, dict):
        raise DesignError(f"design file '{path}': expected a mapping of keys to values")
    unknown = sorted(set(values) - {"questions", "reference_scores"})
    if unknown:
        raise DesignError(
            f"design file '{path}': unknown key '{unknown[0]}' (keys: questions, reference_scores)"
        )
    questions = values.get("questions", DEFAULT_QUESTIONS)
    if questions not in QUESTION_SETS:
        raise DesignError(
            f"design file '{path}': questions must be one of {', '.join(QUESTION_SETS)}, "
            f"got {questions!r}"
        )
    refs = values.get("reference_scores", {}) or {}
    if not isinstance(refs, dict):
        raise DesignError(
            f"design file '{path}': reference_scores must map games to scores, got "
            f"{type(refs).__name__}"
        )
    pairs = []
    for game, score in refs.items():
        try:
            config_lib.check_game(str(game), f"design file '{path}', reference_scores")
        except config_lib.ConfigError as e:
            raise DesignError(str(e)) from None
        if (
            isinstance(score, bool)
            or not isinstance(score, (int, float))
            or not math.isfinite(score)
        ):
            raise DesignError(
                f"design file '{path}': {game}'s reference score must be a finite number, "
                f"got {score!r}"
            )
        pairs.append((str(game), float(score)))
    return Design(questions, tuple(pairs), path)


def check_visits(design: Design, visits: set[int]) -> None:
    """DesignError where the design's questions ask of another number of visits a task than the
    runs make (`VISITS`)."""
    wanted = VISITS.get(design.questions)
    if wanted is not None and visits != {wanted}:
        made = ", ".join(str(v) for v in sorted(visits))
        raise DesignError(
            f"design file '{design.path}': its questions ({design.questions}) ask of {wanted} "
            f"visit{'s' if wanted > 1 else ''} a task; these runs make {made} (another --design: "
            "configs/designs/)"
        )


def find(given: str | Path | None, sweep_dir: Path | None = None) -> AnyDesign:
    """The design a report uses: the one given, else the sweep's design.yaml, else LEGACY."""
    if given is not None:
        return load(given)
    if sweep_dir is not None and (Path(sweep_dir) / FILE).is_file():
        return load(Path(sweep_dir) / FILE)
    return LEGACY
