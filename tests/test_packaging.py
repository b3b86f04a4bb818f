"""The package as pip installs it (not editable, which would hide a subpackage or data file missing
from pyproject): built into a fresh venv, every module imports from there, and a tiny command
runs."""

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_a_non_editable_install_has_every_module_and_runs_a_command(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # the dependencies come from this environment's site-packages, read as a plain directory (its
    # .pth files, among them the editable install's finder, are not run)
    (Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # this environment's pip builds the wheel (with its setuptools) and installs it into the venv
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            python,
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            str(ROOT),
        ],
        check=True,
        cwd=tmp_path,
        env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"},
    )
    every_module = (
        "import importlib, pkgutil, tapd_jax\n"
        f"assert tapd_jax.__file__.startswith({site!r}), tapd_jax.__file__\n"
        "names = [m.name for m in pkgutil.walk_packages(tapd_jax.__path__, 'tapd_jax.')]\n"
        "for name in names:\n"
        "    importlib.import_module(name)\n"
        "from tapd_jax.analysis.runs import load_random\n"
        "assert set(load_random()) >= {'MinAtar/Breakout', 'MinAtar/Seaquest'}\n"
        "print(len(names))\n"
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": ""}
    out = subprocess.run(
        [python, "-c", every_module],
        check=True,
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert int(out.stdout.split()[-1]) > 40  # the modules of every subpackage
    installed = {p.name for p in Path(site).iterdir()}
    assert "tapd_jax" in installed and "studies" not in installed  # the wheel holds no study
    random = subprocess.run(
        [
            venv / "bin" / "tapd-evaluate",
            "--random",
            "--games",
            "MinAtar/Breakout",
            "--episodes",
            "2",
            "--envs",
            "2",
            "--config",
            str(ROOT / "configs" / "minatar.yaml"),
            "--json",
            str(tmp_path / "random.json"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert random.returncode == 0, random.stderr[-2000:]
    assert "MinAtar/Breakout" in random.stdout and (tmp_path / "random.json").exists()
