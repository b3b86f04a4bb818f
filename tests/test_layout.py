"""The package's import rules (README, Layout): each folder imports only the folders below it, no
module imports itself back through others (no cycle), and no module imports another's private
name; the studies (studies/) import the package's public names, and the package never imports a
study. Every import counts, also one inside a function or under `if TYPE_CHECKING:` (an
annotation's import is a dependence all the same)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "tapd_jax"
STUDIES = PACKAGE.parent / "studies"
# each folder, and the folders it may import (besides itself), from the bottom up
MAY_IMPORT = {
    "core": set(),
    "envs": {"core"},
    "experiment": {"core", "envs"},
    "training": {"core", "envs", "experiment"},
    "analysis": {"core", "envs", "experiment"},
    "bench": {"core", "envs", "experiment", "training"},
    "commands": {"core", "envs", "experiment", "training", "analysis", "bench"},
}


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(root: Path = PACKAGE) -> dict[str, Path]:
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def imports(path: Path, known: set[str], top: str = "tapd_jax") -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) of every import of `top` (the package, or the
    studies) in the file; `from package import submodule` counts as importing the submodule."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] == top]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == top:
            names = []
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                if sub in known:
                    out.append((sub, [], node.lineno))
                else:
                    names.append(alias.name)
            if names or not node.names:
                out.append((node.module, names, node.lineno))
    return out


def folder(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in MAY_IMPORT) else None


def layout_violations(root: Path = PACKAGE, studies: Path = STUDIES) -> list[str]:
    """Every import that breaks a folder rule or takes a private name, and every import cycle;
    every package import a study makes of a private or missing name, and every import of a study
    by the package."""
    found = modules(root)
    known = set(found)
    bad, graph = [], {}
    for path in sorted(studies.rglob("*.py")) if studies.is_dir() else []:
        where = path.relative_to(studies.parent)
        for target, names, line in imports(path, known):
            if target not in known:
                bad.append(
                    f"{where}:{line}: imports {target}, which is not a module of the package"
                )
            elif private := [n for n in names if n.startswith("_")]:
                bad.append(f"{where}:{line}: imports private {', '.join(private)} from {target}")
        bad += private_attributes(path, studies, known)
    for name, path in found.items():
        bad += [
            f"{path.relative_to(root.parent)}:{line}: the package imports the study {target}"
            for target, _, line in imports(path, set(), top=studies.name)
        ]
        graph[name] = set()
        here = folder(name)
        for target, names, line in imports(path, known):
            where = f"{path.relative_to(root.parent)}:{line}"
            if target not in known:
                bad.append(f"{where}: imports {target}, which is not a module of the package")
                continue
            graph[name].add(target)
            there = folder(target)
            if here is None and there is not None:
                bad.append(f"{where}: the package root imports {target}")
            elif here and there and there != here and there not in MAY_IMPORT[here]:
                bad.append(f"{where}: {here}/ may not import {there}/ ({target})")
            private = [n for n in names if n.startswith("_") and target != name]
            if private:
                bad.append(f"{where}: imports private {', '.join(private)} from {target}")
        bad += private_attributes(path, root, known)
    return bad + [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]


def private_attributes(path: Path, root: Path, known: set[str]) -> list[str]:
    """`module._name` where `module` is a tapd_jax module imported under that name."""
    tree = ast.parse(path.read_text())
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tapd_jax"):
            for a in node.names:
                if f"{node.module}.{a.name}" in known:
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("tapd_jax") and a.asname:
                    aliases[a.asname] = a.name
    return [
        f"{path.relative_to(root.parent)}:{node.lineno}: reads private "
        f"{node.attr} of {aliases[node.value.id]}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id in aliases
        and node.attr.startswith("_")
        and not node.attr.startswith("__")
    ]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected group of modules that import each other (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph.get(v, ()):
                out.append(sorted(group) + [sorted(group)[0]])

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_keeps_its_import_rules():
    assert layout_violations() == []


def test_every_folder_of_the_package_has_a_rule():
    folders = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders == set(MAY_IMPORT)


@pytest.mark.parametrize(
    "files, expected",
    [
        (
            {"core/a.py": "from tapd_jax.commands.b import main\n", "commands/b.py": ""},
            "core/ may not import commands/",
        ),
        (
            {"core/a.py": "from tapd_jax.core.b import _hidden\n", "core/b.py": "_hidden = 1\n"},
            "imports private _hidden",
        ),
        (
            {"core/a.py": "from tapd_jax.core import b\nb._hidden\n", "core/b.py": ""},
            "reads private _hidden",
        ),
        (
            {
                "core/a.py": "def f():\n    from tapd_jax.core import b\n",
                "core/b.py": "from tapd_jax.core.a import f\n",
            },
            "import cycle",
        ),
        (
            {"envs/a.py": "import tapd_jax.training.b as b\n", "training/b.py": ""},
            "envs/ may not import training/",
        ),
        (
            {"analysis/a.py": "from studies.one import study\n", "studies/one/study.py": ""},
            "the package imports the study studies.one",
        ),
        (
            {"studies/one/study.py": "from tapd_jax.core.b import _hidden\n", "core/b.py": ""},
            "imports private _hidden",
        ),
        (
            {"studies/one/study.py": "from tapd_jax.core import b\nb._hidden\n", "core/b.py": ""},
            "reads private _hidden",
        ),
        ({"studies/one/study.py": "import tapd_jax.tools.gone\n"}, "not a module of the package"),
        # an import for annotations only counts as any other
        (
            {
                "core/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    from tapd_jax.experiment.config import Config\n",
                "experiment/config.py": "",
            },
            "core/ may not import experiment/",
        ),
    ],
)
def test_the_checker_finds_each_kind_of_violation(tmp_path, files, expected):
    root, studies = tmp_path / "tapd_jax", tmp_path / "studies"
    (studies / "one").mkdir(parents=True)
    for sub in MAY_IMPORT:
        (root / sub).mkdir(parents=True)
        (root / sub / "__init__.py").write_text("")
    (root / "__init__.py").write_text("")
    for name, text in files.items():
        (tmp_path / name if name.startswith("studies/") else root / name).write_text(text)
    found = layout_violations(root, studies)
    assert any(expected in v for v in found), found
    for name in files:  # the same files without the offending lines break nothing
        (tmp_path / name if name.startswith("studies/") else root / name).write_text("")
    assert layout_violations(root, studies) == []
