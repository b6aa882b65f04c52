"""The layering of docs/architecture.md, checked on the source: every module is parsed with
``ast`` and its imports of delens (module level and inside functions) are tested against the
rules of its layer; the import graph between modules has no cycle. And the project cites its
own docs: no file git tracks mentions notes that live outside the repository."""

from __future__ import annotations

import ast
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "delens"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def resolve(name: str) -> str:
    """The delens module an imported name lives in (a module, else its package)."""
    while name not in MODULES and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def imports_of(module: str) -> set[str]:
    """The delens modules ``module`` imports (``from pkg import sub`` counts as ``pkg.sub`` when
    ``sub`` is a module)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            names = [f"{base}.{alias.name}" for alias in node.names] if base else []
        else:
            continue
        for name in names:
            if name == "delens" or name.startswith("delens."):
                target = resolve(name)
                if target != module:
                    found.add(target)
    return found


GRAPH = {m: imports_of(m) for m in MODULES}


def layer(module: str) -> str:
    if module == "delens":
        return "package"
    if module in (
        "delens.design",
        "delens.solver",
        "delens.results",
        "delens.progress",
        "delens.refine",
        "delens.failure_columns",
        "delens.viscoelastic",
        "delens.lens_creep",
        "delens.voltage_program",
        "delens.materials",
    ):
        return "api"
    if module == "delens.explore":
        return "explore"
    if module in ("delens.device", "delens.device_creep"):
        return "device"
    if module == "delens.__main__":
        return "cli"
    top = module.split(".")[1]
    layers = {"_core": "core", "reference": "reference", "sweep": "sweep", "studies": "studies", "cli": "cli", "scenes": "scenes"}
    layers["optics"] = "optics"
    return layers[top]


#: Layer -> the layers it may import (docs/architecture.md). ``reference`` is narrower still:
#: only the material formulas and the Design container (see REFERENCE_MAY_IMPORT).
MAY_IMPORT = {
    "core": {"core"},
    "api": {"core", "api"},
    "reference": {"core", "api", "reference"},
    "scenes": set(),
    "optics": {"core", "api", "optics"},
    "device": {"core", "api", "optics", "device"},
    "sweep": {"core", "api", "optics", "scenes", "sweep", "package"},
    "explore": {"core", "api", "optics", "scenes", "sweep", "package"},
    "studies": {"core", "api", "optics", "device", "reference", "scenes", "sweep", "explore", "studies", "package"},
    "cli": {"core", "api", "optics", "device", "reference", "scenes", "sweep", "explore", "studies", "cli", "package"},
    "package": {"api", "optics", "explore", "device"},
}
REFERENCE_MAY_IMPORT = {"delens._core.material", "delens.design"}


def test_every_module_has_a_layer():
    assert len(MODULES) > 30
    for module in MODULES:
        assert layer(module) in MAY_IMPORT, module


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_layers(module):
    own = layer(module)
    bad = sorted(t for t in GRAPH[module] if layer(t) not in MAY_IMPORT[own])
    assert not bad, f"{module} ({own}) imports {bad}, outside what the {own} layer may import: {sorted(MAY_IMPORT[own])}"
    if own == "reference":
        outside = sorted(t for t in GRAPH[module] if layer(t) != "reference" and t not in REFERENCE_MAY_IMPORT)
        assert not outside, f"{module} may share only {sorted(REFERENCE_MAY_IMPORT)} with the solver, imports {outside}"


def test_the_rules_catch_a_violation():
    # the checker itself: a sweep module importing studies, and a core module importing the API
    assert layer("delens.studies.tables") not in MAY_IMPORT[layer("delens.sweep.driver")]
    assert layer("delens.solver") not in MAY_IMPORT[layer("delens._core.newton")]
    assert "delens.studies.tables" in GRAPH["delens.studies.workprecision_analysis"]  # the parser sees real imports
    assert "delens.studies.workprecision_runs" in GRAPH["delens.studies.workprecision"]
    assert "delens._core.material" in GRAPH["delens.reference.scipy_baseline"]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the directed graph as a list of nodes, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                return stack[stack.index(target) :] + [target]
            if target not in state:
                cycle = visit(target)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_no_import_cycle_between_modules():
    # Edges into the root package (``import delens`` for ``__version__``) are left out: Python
    # initialises a package before any of its submodules, so they cannot form an import cycle.
    cycle = find_cycle({m: {t for t in targets if t != "delens"} for m, targets in GRAPH.items() if m != "delens"})
    assert cycle is None, " -> ".join(cycle)
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_no_file_cites_notes_outside_the_repository():
    """The model is documented in docs/model.md; nothing may point at notes the repo lacks."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    needles = ("MODEL" + ".md", "shared" + "/")  # spelled apart, so this file does not match itself
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    hits = []
    for name in filter(None, listed):
        path = ROOT / name.decode()
        if not path.is_file():
            continue
        text = path.read_bytes().decode("utf-8", errors="ignore")
        for number, line in enumerate(text.splitlines(), 1):
            if any(n in line for n in needles):
                hits.append(f"{name.decode()}:{number}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits)


def test_the_design_parameters_are_defined_once():
    """The grid axes, the result frames' parameter columns and the figure code all follow the
    fields of delens.Design (docs/architecture.md, "One source of truth")."""
    from dataclasses import fields

    from delens.design import PARAMETER_DEFAULTS, PARAMETERS, Design
    from delens.studies.figure_data import PARAMETER_COLUMNS
    from delens.sweep.scene import AXES, AXIS_DEFAULTS, REQUIRED_AXES
    from delens.sweep.schema import schema

    assert PARAMETERS == tuple(f.name for f in fields(Design) if f.name != "material") == AXES == PARAMETER_COLUMNS
    assert AXIS_DEFAULTS == PARAMETER_DEFAULTS and set(REQUIRED_AXES) == set(AXES) - set(PARAMETER_DEFAULTS)
    names = schema("table").names
    assert [n for n in names if n in PARAMETERS] == list(PARAMETERS)
    assert [n for n in names if n.startswith("i_")] == [f"i_{a}" for a in PARAMETERS]


def test_the_table_cells_are_the_tables_scene():
    from delens.scenes import scene_path
    from delens.studies import workprecision as wp
    from delens.studies.tables import table_designs
    from delens.sweep.scene import grid_designs, load_scene

    scene = grid_designs(load_scene(scene_path("tables")).axes)
    assert len(table_designs()) == 15 and set(table_designs()) == set(scene)
    assert [d.volume for d in table_designs()][:5] == [0.07] * 5  # volume-major, as the paper's tables read
    assert wp.scene_designs(scene_path("tables")) == scene


IMPORT_EVERYTHING = """
import numba.core.event as event
compiled = []
class Listener(event.Listener):
    def on_start(self, item):
        compiled.append(item.data["dispatcher"].py_func.__name__)
    def on_end(self, item):
        pass
event.register("numba:compile", Listener())
import pkgutil, importlib, delens
for module in pkgutil.walk_packages(delens.__path__, "delens."):
    if not module.name.endswith("__main__"):
        importlib.import_module(module.name)
print(compiled)
"""


def test_importing_delens_compiles_nothing(tmp_path):
    """Every module of the package imported in a fresh process on an empty kernel cache: no
    kernel compiles (kernels compile on first call; a material of the library defined at import
    once compiled the Arruda-Boyce modulus factor, with the compile notice)."""
    import os
    import sys

    environment = dict(os.environ, DELENS_CACHE_DIR=str(tmp_path / "kernels"))
    run = subprocess.run([sys.executable, "-c", IMPORT_EVERYTHING], capture_output=True, text=True, env=environment, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]", run.stdout
    assert "compiling" not in run.stderr, run.stderr


#: The level numba compiles at: read after a compile (numba re-reads its environment on every
#: compile, so the level at import alone would not show a later change of NUMBA_OPT).
OPT_LEVEL = "import sys; {first}; import numba\nnumba.njit(lambda x: x + 1)(1)\nprint(int(numba.config.OPT))"


@pytest.mark.parametrize(
    ("first", "environment", "config_file", "expected"),
    [
        ("import delens", {}, False, 1),  # delens imports numba first: level 1
        ("import delens", {"NUMBA_OPT": "3"}, False, 3),  # the process chose: left alone
        ("import delens", {}, True, 2),  # a .numba_config.yaml chose (opt: 2): left alone
        ("import numba, delens", {}, False, 3),  # numba imported before delens: left alone
    ],
)
def test_the_kernels_compile_at_llvm_level_1_unless_the_process_chose(first, environment, config_file, expected, tmp_path):
    """delens sets numba's ``NUMBA_OPT`` to 1 only where numba is not yet imported and neither
    the variable nor a ``.numba_config.yaml`` chose a level (docs/speed.md: same bits, a shorter
    compile); a compile runs before the level is read."""
    import os
    import sys

    if config_file:
        (tmp_path / ".numba_config.yaml").write_text("opt: '2'\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_OPT"} | environment
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    run = subprocess.run(
        [sys.executable, "-c", OPT_LEVEL.format(first=first)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert int(run.stdout.strip()) == expected
