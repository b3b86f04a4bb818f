"""The committed snapshots results/minatar_paired, results/sequence and results/revisits rebuild
their committed reports from their own CSVs: sweep.md and report.md digit for digit (the bootstrap
is seeded; figures are not compared)."""

from pathlib import Path

from tapd_jax.analysis.sweep_report import build_sweep_report

ROOT = Path(__file__).resolve().parent.parent
SNAPSHOT = Path("results") / "minatar_paired"  # relative: the reports name runs by this path


def _rebuilt(snapshot, out, monkeypatch, borrowed=()) -> str:
    """The snapshot's report rebuilt into `out` (with the runs `borrowed` from other snapshots),
    checked against the committed one -> sweep.md."""
    monkeypatch.chdir(ROOT)
    build_sweep_report(snapshot, out=out, borrowed=borrowed)
    for name in ("sweep.md", "report.md"):
        assert (out / name).read_text() == (snapshot / "report" / name).read_text(), name
    return (out / "sweep.md").read_text()


def test_the_committed_snapshot_rebuilds_its_report(tmp_path, monkeypatch):
    md = _rebuilt(SNAPSHOT, tmp_path, monkeypatch)
    sections = [ln for ln in md.splitlines() if ln.startswith("## ")]
    assert sections[0] == "## The questions"
    asked = [ln for ln in md.splitlines() if ln.startswith("| Does ") and "not asked" not in ln]
    # every question of its methods (it has no Online EWC runs), each over its 3 paired seeds
    assert len(asked) == 3 and "not asked: no online-ewc runs in the comparison" in md
    assert all(ln.split("|")[3].strip() == "3" for ln in asked)


SEQUENCE = Path("results") / "sequence"  # issue 33's main comparison
# its reference arm, a sweep of its own that the report borrows (reported without tests)
PROGNETS = [(Path("results") / "sequence_prognets", "progressive-nets")]


def test_the_sequence_snapshot_rebuilds_its_report(tmp_path, monkeypatch):
    """The four-game sequence's snapshot with its Progressive Nets arm rebuilds its committed
    report; the report asks the sequence's six questions over the 8 seeds, checks the benchmark
    and draws the continual plot."""
    md = _rebuilt(SEQUENCE, tmp_path, monkeypatch, PROGNETS)
    asked = [ln for ln in md.splitlines() if ln.startswith("| Does ")]
    assert [ln.split("|")[2].strip() for ln in asked] == [
        "drop",
        "drop",
        "final",
        "final",
        "first_visit",
        "transfer",
    ]
    assert all(ln.split("|")[3].strip() == "8" for ln in asked)
    assert "## Checks of the benchmark" in md and "progressive-nets (4 runs, 4 finished)" in md
    assert "## Scores across the sequence" in md and (tmp_path / "sequence.png").exists()


REVISITS = Path("results") / "revisits"  # issue 42: every task visited three times
# its from-scratch reference, a sweep of its own with one visit a task
REVISITS_A2C = [(Path("results") / "revisits_a2c", "a2c")]


def test_the_revisits_snapshot_rebuilds_its_report(tmp_path, monkeypatch):
    """The revisits' snapshot (its design.yaml asks the revisits' questions) with its a2c arm
    rebuilds its committed report: the two families of questions, the learning-curve area by task
    and visit (the paper's Table 3 in kind), report.md's normalised score by visit and the
    forward-transfer and learning-curve figures."""
    md = _rebuilt(REVISITS, tmp_path, monkeypatch, REVISITS_A2C)
    asked = [ln.split("|")[2].strip() for ln in md.splitlines() if ln.startswith("| Does ")]
    assert asked == [
        "revisit_gain",
        "visit1_auc",
        "later_visits_auc",
        "final",
        "final",
        "cycle_drop_1",
        "cycle_drop_2",
        "cycle_drop_3",
    ]
    assert "Holm's correction goes over each family of questions apart" in md
    assert "### Learning-curve area by visit" in md and "### Drop by cycle" in md
    report = (tmp_path / "report.md").read_text()
    assert "## Active column on each task after each visit, normalised" in report
    for figure in ("forward_transfer.png", "learning_curves.png", "sequence.png"):
        assert (tmp_path / figure).exists(), figure
