"""The method registry (experiment/methods.py) is the one place methods differ: every method's
declarations hold together, and no other module branches on a method's name."""

import ast
from pathlib import Path

import pytest

from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment import methods
from tapd_jax.training.phases import PHASE_KINDS

PACKAGE = Path(__file__).resolve().parent.parent / "tapd_jax"
TINY = Path(__file__).resolve().parent / "minatar_tiny.yaml"
# where method names may stand as data: the pre-registered questions, each naming the two methods
# it compares (the whole file), and the config's vocabulary of them (only the assignments below)
ALLOWED_NAMES = {"analysis/questions.py"}
ALLOWED_ASSIGNMENTS = {"experiment/config.py": {"METHOD_NAMES", "AGNOSTIC_METHOD", "method"}}
# where cfg.method may be read: the registry, the config's own checks, and the run's name
ALLOWED_READS = {"experiment/methods.py", "experiment/config.py", "commands/train.py"}


@pytest.mark.parametrize("name", list(methods.METHODS))
def test_each_method_declares_what_the_rest_of_the_code_reads(name):
    method = methods.METHODS[name]
    variant, keys = next(iter(method.sweep_variants().items()))
    cfg = config_lib.load(TINY, {**keys, "seed": 0})
    assert cfg.method == name and method.variant_of(cfg.to_dict()) == variant
    phases = methods.schedule(cfg)
    assert {p.kind for p in phases} <= set(PHASE_KINDS)
    # its evaluations score the networks it says keep and learn the tasks (results.csv names a
    # Progressive column `active`)
    scored = {"active" if n == "column" else n for n in methods.evaluated_networks(cfg)}
    assert any(p.kind == "evaluate" for p in phases)
    assert {method.learner, method.keeper} - {""} <= scored
    if method.keeper == "":  # nothing keeps old tasks: plain A2C, the from-scratch reference
        assert method.transfer_reference
    assert cfg.agnostic_phase == method.agnostic_phase
    assert set(method.label_keys) <= set(config_lib.FIELDS)


def test_the_config_accepts_exactly_the_registered_methods():
    for name in methods.METHODS:
        assert config_lib.from_dict({"method": name}).method == name
    with pytest.raises(config_lib.ConfigError, match="unknown method 'zork'"):
        config_lib.from_dict({"method": "zork"})
    assert set(methods.SWEEP_METHODS) == {
        v for m in methods.METHODS.values() for v in m.sweep_variants()
    }


def method_knowledge(root: Path = PACKAGE) -> list[str]:
    """Every place outside the registry that names a method (a string equal to a method's or a
    sweep variant's name) or reads cfg.method (docstrings aside)."""
    names = set(methods.METHODS) | set(methods.SWEEP_METHODS)
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel == "experiment/methods.py":
            continue
        tree = ast.parse(path.read_text())
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef))
            and node.body
            and isinstance(node.body[0], ast.Expr)
            and isinstance(node.body[0].value, ast.Constant)
        }
        allowed = {
            id(inner)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Assign, ast.AnnAssign))
            for target in (node.targets if isinstance(node, ast.Assign) else [node.target])
            if isinstance(target, ast.Name) and target.id in ALLOWED_ASSIGNMENTS.get(rel, ())
            for inner in ast.walk(node)
        }
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and node.value in names
                and id(node) not in docstrings | allowed
                and rel not in ALLOWED_NAMES
            ):
                found.append(f"{rel}:{node.lineno}: names method {node.value!r}")
            if (
                isinstance(node, ast.Attribute)
                and node.attr == "method"
                and isinstance(node.value, (ast.Name, ast.Attribute))
                and getattr(node.value, "id", getattr(node.value, "attr", "")) == "cfg"
                and rel not in ALLOWED_READS
            ):
                found.append(f"{rel}:{node.lineno}: reads cfg.method")
    return found


def test_no_module_but_the_registry_branches_on_the_method():
    assert method_knowledge() == []


def test_the_method_check_finds_a_branch_on_a_method_name(tmp_path):
    root = tmp_path / "tapd_jax"
    (root / "training").mkdir(parents=True)
    (root / "experiment").mkdir(parents=True)
    (root / "experiment" / "config.py").write_text(
        'METHOD_NAMES = ("tapd", "a2c")\nDEFAULT = "a2c"\n'
    )
    (root / "training" / "learner.py").write_text(
        'def f(cfg):\n    """Not for tapd."""\n    return cfg.method == "tapd"\n'
    )
    assert sorted(method_knowledge(root)) == [
        "experiment/config.py:2: names method 'a2c'",  # outside the vocabulary's assignments
        "training/learner.py:3: names method 'tapd'",
        "training/learner.py:3: reads cfg.method",
    ]
