"""No module of simulate/ or analyze/ imports from a layer above its own (issue 24), and
analyze never imports simulate. The layer order is declared here, once; docs/layout.md
describes the same tree."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# bottom first; a module belongs to the first layer one of whose names is it or a package
# above it (the longest match wins), and may import from its own layer and those below it.
# analyze as a whole sits below simulate: simulate may read the analysis side, never the
# other way round.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("analyze.text", "analyze.expressions", "analyze.locked_files", "analyze.mcap_wire", "analyze.output",
     "analyze.exact", "analyze.references"),
    ("analyze.description",),
    ("analyze.geometry", "analyze.recordings", "analyze.sections"),
    ("analyze.recomputed",),
    ("analyze.drift",),
    ("analyze.summary", "analyze.figures", "analyze.bounds", "analyze.replay"),
    ("analyze.comparison", "analyze.pytest_plugin"),
    ("analyze.report",),
    ("analyze.cli", "analyze.startup", "analyze", "analyze.__main__"),
    ("simulate.errors",),
    ("simulate.models",),
    ("simulate.formulations",),
    ("simulate.kernels",),
    ("simulate.backends",),
    ("simulate.recording", "simulate.scene"),
    ("simulate.run",),
    ("simulate.log",),
    ("simulate.study", "simulate.long_study", "simulate.sweep", "simulate.sweep_preload", "simulate.mujoco",
     "simulate.side_by_side", "simulate.live"),
    ("simulate", "simulate.__main__", "simulate.cli"),  # the package's lazy front door, and the command
)


def layer(module: str) -> int | None:
    """The layer of ``module`` (a dotted name), by its longest declared prefix."""
    best, depth = None, -1
    for index, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                best, depth = index, name.count(".")
    return best


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported(path: Path) -> set[str]:
    """Every project module ``path`` imports, at any depth of its code (a function's lazy
    import counts as much as the module's own)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:  # ``from simulate import run`` imports simulate.run
                submodule = f"{node.module}.{alias.name}"
                place = ROOT.joinpath(*submodule.split("."))
                names.add(submodule if place.with_suffix(".py").exists() or place.is_dir() else node.module)
        elif isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}: a relative import (the layering reads absolute ones)")
    return {name for name in names if name.split(".")[0] in ("simulate", "analyze")}


def modules() -> list[Path]:
    return sorted(path for package in ("simulate", "analyze") for path in (ROOT / package).rglob("*.py"))


def test_every_module_has_a_layer():
    assert [module_name(path) for path in modules() if layer(module_name(path)) is None] == []


def test_no_module_imports_from_a_layer_above_it():
    upward = [f"{module_name(path)} (layer {layer(module_name(path))}) imports {name} (layer {layer(name)})"
              for path in modules() for name in sorted(imported(path))
              if layer(name) is None or layer(name) > layer(module_name(path))]
    assert upward == []


def test_analyze_never_imports_simulate():
    assert [(module_name(path), name) for path in modules() if module_name(path).startswith("analyze")
            for name in imported(path) if name.split(".")[0] == "simulate"] == []


def test_the_check_sees_an_upward_import(tmp_path):
    """The check itself: a formulation that imported a backend would be caught."""
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from simulate.backends import scipy_ivp\n")
    assert imported(source) == {"simulate.backends.scipy_ivp"}
    assert layer("simulate.backends.scipy_ivp") > layer("simulate.formulations.projection")
    assert layer("simulate") > layer("simulate.kernels.templates") > layer("analyze.cli")
