"""The layer contracts of DESIGN.md, read from the source (every import, also inside functions).

- the core (``locmap/*.py``) imports no domain package and not the top layer;
- the localizers (``slam``, ``rssi``) import neither ``mapping`` nor ``traversability``;
- ``mapping`` imports neither ``traversability`` nor ``slam`` nor ``rssi``;
- ``traversability`` imports no localizer package;
- the simulation (``locmap.sim``) imports no localizer, mapping or traversability package;
- nothing imports the study (``locmap.study``) but the CLI (``locmap.cli``) and the study itself;
- nothing imports the CLI but the entry point ``locmap/__main__.py``.

A deliberately added forbidden import is caught (``test_a_forbidden_import_is_caught``).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("locmap", "slam", "rssi", "mapping", "traversability")
DOMAIN = ("locmap.sim", "slam", "rssi", "mapping", "traversability")
TOP = ("locmap.study", "locmap.cli")


def _layer(module: str) -> str:
    """The layer a module belongs to."""
    for top in (*TOP, "locmap.sim"):
        if module == top or module.startswith(top + "."):
            return top
    if module.startswith("locmap"):
        return "core"
    return module.split(".")[0]


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


#: layer -> the packages it must not import
FORBIDDEN = {
    "core": (*DOMAIN, *TOP),
    "slam": ("mapping", "traversability", *TOP),
    "rssi": ("mapping", "traversability", *TOP),
    "mapping": ("traversability", "slam", "rssi", *TOP),
    "traversability": ("slam", "rssi", *TOP),
    "locmap.sim": ("slam", "rssi", "mapping", "traversability", *TOP),
    "locmap.study": ("locmap.cli",),
    "locmap.cli": (),
}
#: modules allowed to break their layer's rule, and why
EXCEPTIONS = {"locmap.__main__": "the console entry point runs the CLI"}


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the package
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.append((node.lineno, name))
            # ``from locmap import study`` imports the submodule
            found += [(node.lineno, f"{name}.{a.name}") for a in node.names if a.name != "*"]
    return found


def layer_violations(root: Path) -> list[str]:
    """Every import in the packages under ``root`` that breaks a layer rule."""
    bad = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            module = ".".join(parts)
            if module in EXCEPTIONS:
                continue
            layer = _layer(module)
            for lineno, name in _imports(path, module):
                if _layer(name) == layer:
                    continue
                if _within(name, FORBIDDEN.get(layer, ())):
                    bad.append(f"{path.relative_to(root)}:{lineno}: {layer} imports {name}")
    return sorted(set(bad))


def test_the_tree_keeps_the_layer_contracts():
    assert layer_violations(ROOT) == []


@pytest.mark.parametrize(
    ("where", "line", "expected"),
    [
        ("locmap/metrics.py", "import traversability.models", "core imports traversability"),
        ("locmap/geometry.py", "from locmap.study import run_study", "core imports locmap.study"),
        ("slam/ekf.py", "from mapping import build", "slam imports mapping"),
        ("rssi/bp.py", "import traversability", "rssi imports traversability"),
        ("mapping/grid.py", "from slam.ekf import EKFSlam", "mapping imports slam"),
        ("traversability/__init__.py", "import rssi.network", "traversability imports rssi"),
        ("locmap/sim/world.py", "from mapping import build", "locmap.sim imports mapping"),
        ("mapping/fill.py", "from locmap import study", "mapping imports locmap.study"),
    ],
)
def test_a_forbidden_import_is_caught(tmp_path, where, line, expected):
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    target = tmp_path / where
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(f"def f():\n    {line}\n")  # inside a function: still caught
    assert any(expected in v for v in layer_violations(tmp_path))


def test_allowed_imports_are_not_flagged(tmp_path):
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
    (tmp_path / "mapping" / "bench.py").write_text("import locmap.sim.terrain\nimport numpy\n")
    (tmp_path / "locmap" / "study").mkdir()
    (tmp_path / "locmap" / "study" / "run.py").write_text("import traversability, slam, mapping\n")
    (tmp_path / "locmap" / "cli").mkdir()
    (tmp_path / "locmap" / "cli" / "x.py").write_text("from locmap.study import run\n")
    assert layer_violations(tmp_path) == []


HEAVY = ("scipy", "h5py", "torch", "pybullet", "open3d", "matplotlib", "tqdm", "sklearn", "gtsam")


def test_import_locmap_is_cheap():
    """``import locmap`` (and its face's names) loads no heavy or domain module."""
    code = (
        "import sys, locmap, locmap.errors, locmap.registry; "
        "print(' '.join(sorted(m for m in sys.modules)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    loaded = {m.split(".")[0] for m in out} | {".".join(m.split(".")[:2]) for m in out}
    assert not loaded & {*HEAVY, "slam", "rssi", "mapping", "traversability"}, sorted(
        loaded & {*HEAVY, "slam", "rssi", "mapping", "traversability"}
    )
    assert not loaded & {"locmap.sim", "locmap.study", "locmap.cli"}
