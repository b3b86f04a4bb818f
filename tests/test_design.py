"""A report's design (analysis.design): its file's checks, which design a report takes, and that a
design decides the questions and the references over what old runs' configs record."""

import json
from pathlib import Path

import pytest
import yaml
from helpers import FINETUNE, PC, REFERENCE, A, B, make_run

from tapd_jax.analysis import design as design_lib
from tapd_jax.analysis import metrics, questions
from tapd_jax.analysis.comparison import Comparison
from tapd_jax.analysis.report import build_report
from tapd_jax.analysis.runs import load_run
from tapd_jax.commands import report as report_command
from tapd_jax.commands import snapshot
from tapd_jax.commands.sweep import _design_text, _namesake
from tapd_jax.commands.sweep_grid import GridError


def _file(tmp_path, values, name="d.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(values) if not isinstance(values, str) else values)
    return path


@pytest.mark.parametrize(
    "values, message",
    [
        ({"questions": "sequence", "margin": 1}, "unknown key 'margin'"),
        ({"questions": "all"}, "questions must be one of two-task, sequence, revisits"),
        ({"reference_scores": [1.0, 2.0]}, "reference_scores must map games to scores, got list"),
        ({"reference_scores": {"Zork": 1.0}}, "unknown game 'Zork'"),
        ({"reference_scores": {A: float("nan")}}, "reference score must be a finite number"),
        ({"reference_scores": {A: True}}, "reference score must be a finite number"),
        ("[1, 2]", "expected a mapping"),
        ("a: [", "not valid YAML"),
    ],
)
def test_a_bad_design_file_is_one_line_naming_the_file(tmp_path, values, message):
    path = _file(tmp_path, values)
    with pytest.raises(design_lib.DesignError, match=message) as e:
        design_lib.load(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)
    with pytest.raises(design_lib.DesignError, match="No such file"):
        design_lib.load(tmp_path / "missing.yaml")


def test_the_committed_designs_load():
    designs = sorted((Path(__file__).resolve().parents[1] / "configs/designs").glob("*.yaml"))
    names = ["minatar", "minatar_revisits", "minatar_sequence", "minatar_short"]
    assert [d.stem for d in designs] == names
    loaded = {d.stem: design_lib.load(d) for d in designs}
    assert [loaded[k].questions for k in names] == ["two-task", "revisits", "sequence", "two-task"]
    assert loaded["minatar_short"].reference_scores == loaded["minatar"].reference_scores
    assert (
        loaded["minatar_revisits"].reference_scores == loaded["minatar_sequence"].reference_scores
    )


def test_a_design_is_given_else_the_sweeps_else_the_runs_configs(tmp_path):
    given = _file(tmp_path, {"questions": "sequence"})
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    assert design_lib.find(None, sweep) is design_lib.LEGACY
    _file(sweep, {"questions": "revisits"}, design_lib.FILE)
    assert design_lib.find(None, sweep).questions == "revisits"
    assert design_lib.find(given, sweep).questions == "sequence"


def test_a_design_decides_the_questions_and_references_over_the_runs_configs(tmp_path):
    # runs written before design files: two-task questions, REFERENCE in their configs
    paths = [
        make_run(tmp_path / "runs", f"{name}_s{seed}", method, seed, scores)
        for seed in range(2)
        for name, method, scores in (("pc", "progress-compress", PC), ("ft", "finetune", FINETUNE))
    ]
    runs = [load_run(p, []) for p in paths]
    legacy = Comparison(runs, metrics.normaliser(runs, None, []))
    assert legacy.questions == questions.QUESTIONS
    problems = []
    design = design_lib.load(
        _file(tmp_path, {"questions": "sequence", "reference_scores": {A: 9.0}})
    )
    norm = metrics.normaliser(runs, None, problems, design)
    assert norm.reference == {A: 9.0}  # the design's, not the runs' {A: 5, B: 10}
    assert any(f"no reference score for {B} in the design" in p for p in problems)
    assert Comparison(runs, norm, design).questions == questions.SEQUENCE_QUESTIONS
    # the report says whose references it used
    legacy_md = build_report(paths, tmp_path / "old").read_text()
    new_md = build_report(paths, tmp_path / "new", design=design).read_text()
    assert "the config's reference_scores" in legacy_md, legacy_md
    assert "the design's reference_scores" in new_md and "the config's" not in new_md


def test_report_refuses_a_bad_design_in_one_line(tmp_path, capsys):
    run = make_run(tmp_path, "r", "finetune", 0, FINETUNE)
    bad = _file(tmp_path, {"questions": "all"})
    assert report_command.main([str(run), "--design", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "questions must be one of" in err[0]


def test_a_sweep_keeps_its_design_and_refuses_another(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    one = _file(tmp_path, {"questions": "sequence", "reference_scores": REFERENCE}, "one.yaml")
    other = _file(tmp_path, {"questions": "revisits"}, "other.yaml")
    assert _design_text(None, sweep) is None
    text = _design_text(str(one), sweep)
    (sweep / design_lib.FILE).write_text(text)
    assert _design_text(str(one), sweep) == text  # the same again: resumes
    with pytest.raises(GridError, match="holds another design"):
        _design_text(str(other), sweep)
    with pytest.raises(GridError, match="questions must be one of"):
        _design_text(str(_file(tmp_path, {"questions": 3})), sweep)
    # a config's namesake in designs/ beside it is the default
    root = Path(__file__).resolve().parents[1]
    assert _namesake(str(root / "configs/minatar.yaml")) == str(
        root / "configs/designs/minatar.yaml"
    )
    assert _namesake(str(root / "configs/quick.yaml")) is None
    assert _namesake(None) is None
    # a snapshot of the sweep keeps it
    (sweep / "sweep.json").write_text(json.dumps({"config": "", "points": []}))
    (sweep / "config.yaml").write_text("{}\n")
    assert snapshot.main([str(sweep), "--out", str(tmp_path / "snap")]) == 0
    assert (tmp_path / "snap" / design_lib.FILE).read_text() == text
    assert B in text


def test_a_design_asks_of_the_visits_the_runs_make(tmp_path):
    sequence = design_lib.load(_file(tmp_path, {"questions": "sequence"}))
    revisits = design_lib.load(_file(tmp_path, {"questions": "revisits"}, "r.yaml"))
    two = design_lib.load(_file(tmp_path, {"questions": "two-task"}, "t.yaml"))
    design_lib.check_visits(sequence, {1})
    design_lib.check_visits(revisits, {3})
    design_lib.check_visits(two, {1, 2, 3})  # the two-task questions ask any number
    with pytest.raises(design_lib.DesignError, match=r"ask of 1 visit a task; these runs make 3"):
        design_lib.check_visits(sequence, {3})
    with pytest.raises(
        design_lib.DesignError, match=r"ask of 3 visits a task; these runs make 1, 3"
    ):
        design_lib.check_visits(revisits, {1, 3})


def test_bin_sweep_refuses_a_design_of_other_visits_and_keeps_a_sweeps_own(tmp_path, capsys):
    """Nothing runs: each call stops at the grid's checks (one line, exit 2)."""
    from tapd_jax.commands import sweep

    root = Path(__file__).resolve().parents[1]
    seq = str(root / "configs/minatar_sequence.yaml")
    out = tmp_path / "s"
    base = ["--config", seq, "--methods", "finetune", "--seeds", "0", "--sweep-dir", str(out)]
    # the config's namesake asks of one visit: three visits need the revisits design
    assert sweep.main([*base, "--set", "num_visits=3", "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "minatar_sequence.yaml': its questions (sequence) ask of 1" in err[0]
    assert not out.exists()
    assert sweep.main([*base, "--set", "questions=revisits"]) == 2
    assert "'questions' is a report's, not a run's" in capsys.readouterr().err
    # a sweep that holds a design keeps it when no --design is given (no namesake in its place)
    from tapd_jax.commands.sweep_grid import parse_grid
    from tapd_jax.experiment.config import load

    points = parse_grid(seq, "finetune", "0", [])
    configs = {p.name: load(seq, p.overrides).to_dict() for p in points}
    grid = {"config": Path(seq).read_text(), "points": [p.to_dict() for p in points]}
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps({**grid, "configs": configs}))
    (out / design_lib.FILE).write_text("questions: revisits\n")
    assert _design_text(None, out) is None
    assert sweep.main([*base, "--no-report"]) == 2  # 1 visit against the held revisits design
    assert "its questions (revisits) ask of 3 visits" in capsys.readouterr().err
