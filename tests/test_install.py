"""The install path: the wheel carries the package and every file of ``sim/``, and the installed ``secnav`` runs
from a folder outside the checkout, reads its packaged assets and writes only into the current directory.

The wheel is built from a copy of the sources (so no ``build/`` or ``*.egg-info`` lands in the checkout, and no
stale ``build/lib`` of an earlier build leaks into it), offline, with the project's own setuptools. It is
installed with ``--no-deps`` into a throwaway virtualenv whose dependencies come from the project's environment
through a ``.pth`` line: a path in a ``.pth`` file is put on ``sys.path`` but its own ``.pth`` files are not run,
so the editable install of the checkout stays invisible and the installed copy is what runs. The episodes it
drives are checked against the same episodes run from the checkout (the pipeline is deterministic), which
proves the packaged scenes, meshes, textures, detector, stereo and sensor models are the committed ones.
"""

from __future__ import annotations

import ast
import csv
import json
import os
import re
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from conftest import REPO

RENDERED = ["--path", "pc1-p1", "--resolution", "240x180", "--time-limit", "3", "--quiet"]
"""A short rendered episode: small images, 3 simulated seconds, enough captures for the detector to fix."""
MODEL = ["--perception", "model", "--quiet"]
"""The default model-perception episode (the first path of the default scenario), to the goal."""
SOURCES = ("pyproject.toml", "README.md", "secnav", "sim")


EXTRA_ONLY = {"torch": "train", "ultralytics": "train", "ray": "ray"}
"""Imports that only an extra provides, imported inside functions: training and the ultralytics backend (``train``),
the sweep engine's cluster backend (``ray``)."""


def _requirement_names(requirements: list[str]) -> set[str]:
    return {_normalise(re.match(r"[A-Za-z0-9._-]+", r).group()) for r in requirements}


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def _third_party_imports() -> dict[str, list[tuple[Path, bool]]]:
    """Every third-party top-level module ``secnav/`` imports, with where and whether at module level."""
    out: dict[str, list[tuple[Path, bool]]] = {}
    for path in sorted((REPO / "secnav").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top_level = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                modules = [node.module]
            else:
                continue
            for module in modules:
                top = module.split(".")[0]
                if top not in sys.stdlib_module_names and top not in ("secnav", "__future__"):
                    out.setdefault(top, []).append((path, id(node) in top_level))
    return out


def _run(cmd: list[str | Path], cwd: Path, env: dict[str, str], ok: tuple[int, ...] = (0,)) -> str:
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode in ok, f"{cmd}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``root`` with its size and modification time: what a write would change."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> dict[str, str]:
    """The environment of every command: the checkout off ``sys.path``, a private cache folder."""
    out = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    out["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    out["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    out["OPENBLAS_NUM_THREADS"] = "1"
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory, env) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(REPO / name, src / name)
    dist = tmp_path_factory.mktemp("dist")
    pip = [sys.executable, "-m", "pip"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", "-w", dist, src], src, env)
    (built,) = dist.glob("secnav-*.whl")
    return built


@pytest.fixture(scope="module")
def venv(tmp_path_factory, wheel, env) -> Path:
    """A virtualenv holding only the installed wheel, with the project's dependencies reachable."""
    root = tmp_path_factory.mktemp("venv")
    _run([sys.executable, "-m", "venv", "--without-pip", root], root, env)
    python = root / "bin" / "python"
    purelib = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], root, env).strip()
    Path(purelib, "secnav-test-dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    pip = [sys.executable, "-m", "pip", "--python", python]
    _run([*pip, "install", "--no-deps", "--no-index", "-q", wheel], root, env)
    return root


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    cwd = tmp_path_factory.mktemp("work")
    assert not cwd.resolve().is_relative_to(REPO)
    return cwd


def test_the_wheel_holds_every_module_and_every_file_of_sim_and_nothing_else(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    version = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    dist_info = f"secnav-{version}.dist-info/"
    modules = {p.relative_to(REPO).as_posix() for p in (REPO / "secnav").rglob("*.py")}
    shipped = {p.relative_to(REPO).as_posix() for p in (REPO / "sim").rglob("*") if p.is_file()}
    tracked = subprocess.run(["git", "ls-files", "sim"], cwd=REPO, capture_output=True, text=True)
    if tracked.returncode == 0 and tracked.stdout:  # a git checkout: what git tracks, not what lies around
        shipped = set(tracked.stdout.split())
    assert shipped and modules
    expected = modules | {"secnav/_sim/" + name.removeprefix("sim/") for name in shipped}
    assert {n for n in names if not n.startswith(dist_info)} == expected
    assert f"{dist_info}entry_points.txt" in names


def test_the_base_install_carries_what_the_package_imports_and_no_more():
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    base = _requirement_names(project["dependencies"])
    extras = {name: _requirement_names(reqs) for name, reqs in project["optional-dependencies"].items()}
    assert not base & {"torch", "torchvision", "ultralytics", "hypothesis", "evo", "ray", "pytest"}
    assert "ray==2.60.0" in project["optional-dependencies"]["ray"]
    distributions = metadata.packages_distributions()  # import name -> the installed distributions providing it
    for module, places in _third_party_imports().items():
        provided_by = {_normalise(d) for d in distributions.get(module, [])}
        if module in EXTRA_ONLY:
            assert provided_by & extras[EXTRA_ONLY[module]], f"{module}: not in the {EXTRA_ONLY[module]} extra"
            eager = [str(p.relative_to(REPO)) for p, at_top in places if at_top]
            assert not eager, f"{module} is imported at module level in {eager}: the base install lacks it"
        else:
            assert provided_by & base, f"{module} (from {places[0][0].relative_to(REPO)}): not a base dependency"


def test_the_installed_package_is_what_runs(venv, workdir, env):
    code = (
        "import secnav, secnav.description.resources as r;"
        "print(secnav.__file__); print(r.IN_CHECKOUT); print(r.DEFAULT_SCENARIO); print(r.BUILD_DIR)"
    )
    file, in_checkout, scenario, build = _run([venv / "bin" / "python", "-c", code], workdir, env).split("\n")[:4]
    assert Path(file).is_relative_to(venv) and in_checkout == "False"
    assert Path(scenario).is_relative_to(venv) and Path(scenario).is_file()
    assert Path(build) == Path(env["XDG_CACHE_HOME"]) / "secnav"
    version = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    assert _run([venv / "bin" / "secnav", "--version"], workdir, env).strip() == f"secnav {version}"
    checked = _run([venv / "bin" / "secnav", "check"], workdir, env)
    assert checked.count("valid: ") == len(list((REPO / "sim" / "scenes").glob("*.yaml")))
    assert str(venv) in checked


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        return list(csv.reader(f))


def test_installed_episodes_run_outside_the_checkout_and_write_only_there(venv, workdir, env):
    before = _tree(venv)
    secnav = venv / "bin" / "secnav"
    _run([secnav, "run", *RENDERED, "--record", "out/ep.rrd"], workdir, env, ok=(0, 1))  # a timeout exits 1
    _run([secnav, "run", *MODEL, "--out", "out/model"], workdir, env)
    assert _tree(venv) == before, "the installed package was written to"

    rendered = json.loads((workdir / "out" / "run" / "summary.json").read_text())
    model = json.loads((workdir / "out" / "model" / "summary.json").read_text())
    for summary, perception in ((rendered, "rendered"), (model, "model")):
        assert Path(summary["scenario"]).is_relative_to(venv)  # the packaged default, as given
        assert summary["perception"] == perception and summary["path"] == "pc1-p1"
    assert rendered["fixes"] > 0  # the packaged detector and stereo calibration found and ranged landmarks
    assert model["status"] == "goal" and model["reached_goal"]
    assert (workdir / "out" / "ep.rrd").stat().st_size > 0
    for folder in ("run", "model"):
        for name in ("trajectory.csv", "truth.tum", "estimate.tum"):
            assert (workdir / "out" / folder / name).stat().st_size > 0

    # The same episodes from the checkout: the packaged assets are the committed ones, byte for byte in effect.
    reference = workdir.parent / f"{workdir.name}-checkout"
    reference.mkdir()
    checkout_env = {**env, "PYTHONPATH": str(REPO)}
    _run([sys.executable, "-m", "secnav", "run", *RENDERED], reference, checkout_env, ok=(0, 1))
    _run([sys.executable, "-m", "secnav", "run", *MODEL, "--out", "out/model"], reference, checkout_env)
    for folder in ("run", "model"):
        installed, checkout = workdir / "out" / folder, reference / "out" / folder
        assert _rows(installed / "trajectory.csv") == _rows(checkout / "trajectory.csv")
