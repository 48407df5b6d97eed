"""The layer rules of docs/design.md, checked on the import graph of ``secnav/`` (every import, lazy ones too).

The graph is read from the source with :mod:`ast`, so a rule breaks as soon as someone writes the import, whether
or not a test happens to execute it. A second check imports the pure modules in a fresh interpreter and looks at
``sys.modules``, which also catches what an allowed third-party import drags in.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from secnav.description.resources import PROJECT_ROOT as ROOT

PACKAGE = ROOT / "secnav"

HEAVY = ("mujoco", "dm_control", "trimesh", "PIL", "cv2", "onnxruntime", "rerun", "ultralytics", "torch")
"""Third-party packages that a pure layer must not import."""


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports (absolute names; ``from secnav.x import y`` gives secnav.x.y if that is a
    module of ours, else secnav.x)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            out.add(module)
            for alias in node.names:
                if f"{module}.{alias.name}" in MODULES:
                    out.add(f"{module}.{alias.name}")
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _internal(targets: set[str]) -> set[str]:
    return {t for t in targets if t in MODULES}


def _in(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


def _violations(sources: str | tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    sources = (sources,) if isinstance(sources, str) else sources
    bad = []
    for name, targets in GRAPH.items():
        if any(_in(name, s) for s in sources):
            bad += [f"{name} imports {t}" for t in sorted(targets) if any(_in(t, f) for f in forbidden)]
    return bad


def test_the_graph_is_read():
    # The rules below pass trivially on an empty graph: make sure the parser sees the imports we know of.
    assert "secnav.description.scenario" in GRAPH["secnav.world.build"]
    assert "secnav.perception.trilateration" in GRAPH["secnav.perception.lanbloc"]
    assert "mujoco" in GRAPH["secnav.world.build"]
    assert _violations("secnav.world", ("mujoco",)), "the rule checker finds nothing where an import exists"


def test_description_is_pure():
    others = tuple(m for m in MODULES if not _in(m, "secnav.description") and m != "secnav")
    assert _violations("secnav.description", HEAVY + others) == []


@pytest.mark.parametrize("layer", ["secnav.estimation", "secnav.guidance", "secnav.metrics"])
def test_estimation_and_guidance_import_no_mujoco_world_or_perception(layer):
    assert _violations(layer, (*HEAVY, "secnav.world", "secnav.env", "secnav.perception", "secnav.episode")) == []


def test_perception_imports_neither_env_nor_world():
    assert _violations("secnav.perception", ("mujoco", "dm_control", "secnav.world", "secnav.env")) == []


def test_navigator_reads_observations_only():
    # The navigator may know the mission (description), its own perception, estimation and guidance, never the
    # simulator that holds the ground truth.
    forbidden = ("mujoco", "dm_control", "secnav.world", "secnav.env", "secnav.episode", "secnav.recording")
    assert _violations(("secnav.navigator", "secnav.defences"), forbidden) == []


def test_the_kinematic_world_needs_no_simulator():
    # The paper's own protocol: the motion model, the sensor model and the navigator's maths, never MuJoCo.
    forbidden = ("mujoco", "dm_control", "secnav.world", "secnav.env", "secnav.sensors", "secnav.episode")
    assert _violations("secnav.kinematic", (*forbidden, "secnav.recording", "secnav.sweep")) == []


def test_nothing_imports_the_cli():
    entry_points = ("secnav.cli", "secnav.__main__", "secnav.battlefield.__main__")  # `python -m` entry points
    bad = [
        f"{name} imports {t}"
        for name, targets in GRAPH.items()
        if not any(_in(name, e) for e in entry_points)
        for t in sorted(targets)
        if _in(t, "secnav.cli")
    ]
    assert bad == []


def _cycles() -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), over the internal graph."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(_internal(GRAPH[v])):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert _cycles() == []


def test_cycle_finder_finds_a_cycle(monkeypatch):
    monkeypatch.setitem(GRAPH, "secnav.description.camera", {*GRAPH["secnav.description.camera"], "secnav.cli"})
    monkeypatch.setitem(GRAPH, "secnav.cli", {*GRAPH["secnav.cli"], "secnav.description.camera"})
    assert any("secnav.cli" in c and "secnav.description.camera" in c for c in _cycles())


def test_mujoco_gl_is_set_in_one_place():
    setters = [
        str(p.relative_to(ROOT))
        for p in [*PACKAGE.rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"), *(ROOT / "experiments").glob("*.py")]
        if 'environ.setdefault("MUJOCO_GL"' in p.read_text(encoding="utf-8")
        or 'environ["MUJOCO_GL"]' in p.read_text(encoding="utf-8")
    ]
    assert setters == ["secnav/__init__.py"]


@pytest.mark.parametrize(
    "module",
    [
        "secnav.description.scenario",
        "secnav.description.catalog",
        "secnav.description.geometry",
        "secnav.estimation.ekf",
        "secnav.guidance.controller",
        "secnav.perception.lanbloc",
        "secnav.perception.sensor_model",
        "secnav.navigator",
        "secnav.defences",
        "secnav.estimation.integrity",
        "secnav.estimation.landmark_monitor",
        "secnav.kinematic",
    ],
)
def test_pure_modules_load_no_simulator(module):
    code = (
        f"import sys, {module}; "
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in ('mujoco', 'dm_control', 'trimesh') "
        "or k.startswith('secnav.world') or k.startswith('secnav.env') or k.startswith('secnav.cli')); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, f"{module} loads {res.stdout.strip()} {res.stderr[-500:]}"
