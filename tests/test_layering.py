"""The layers import downward only: models <- planner <- robot, and no module imports itself back;
each task kind is one package that the loader reaches through the registry only; no file is over 400 lines.

The graph is read from the source with ``ast``: every ``import`` statement of
a module counts, at the top, inside functions and under ``TYPE_CHECKING``
alike; relative imports are resolved; ``from package import name`` is an
edge to ``package.name`` when that is a module, else to ``package``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "planner", "robot")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules (dotted names) ``name`` imports; inside the packages, resolved to a module in ``known``."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            targets = [f"{stem}.{alias.name}" if f"{stem}.{alias.name}" in known else stem for alias in node.names]
        else:
            continue
        for t in targets:
            while t not in known and "." in t and t.split(".")[0] in PACKAGES:
                t = t.rpartition(".")[0]
            out.add(t)
    out.discard(name)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {name: _imports(name, path, known) for name, path in mods.items()}


def _top(module: str) -> str:
    return module.split(".")[0]


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph between its own modules, as ``[a, b, ..., a]``, or ``None``."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if v not in graph:
                continue
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state:
            found = visit(u)
            if found:
                return found
    return None


def test_the_graph_sees_the_packages_and_their_imports():
    graph = _graph()
    assert {"models.bgmm", "planner.loop", "planner.qfit.fit", "robot.registry", "robot.tasks.loader"} <= set(graph)
    assert "planner.qfit.objective" in graph["planner.qfit.fit"]  # a relative import, resolved
    assert "robot.panda.task" in graph["robot.panda.collision"]  # an import under TYPE_CHECKING
    assert "robot.panda.scene" in graph["robot.panda.world"]  # an import inside a function


def test_planner_and_models_import_no_robot():
    bad = sorted((m, t) for m, ts in _graph().items() if _top(m) in ("models", "planner") for t in ts if _top(t) == "robot")
    assert not bad, f"imports of robot from below it: {bad}"


def test_models_import_no_planner():
    bad = sorted((m, t) for m, ts in _graph().items() if _top(m) == "models" for t in ts if _top(t) == "planner")
    assert not bad, f"imports of planner from models: {bad}"


def test_no_import_cycle():
    cycle = _find_cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_reports_a_cycle():
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b", "numpy"}, "b": set()}) is None


def test_importing_planner_loads_no_robot_nor_its_libraries():
    code = (
        "import json, sys\n"
        "import planner, planner.loop, planner.query, planner.qfit, planner.problems, planner.figures\n"
        "import planner.multistart, planner.target, planner.terms, planner.constraints\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('robot', 'pinocchio', 'fcl', 'mujoco'))\n"
        "print(json.dumps(bad))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []


def _kinds() -> list[str]:
    """The task kinds: the packages ``robot/<kind>/`` with a task-file parser."""
    return sorted(p.parent.name for p in (ROOT / "robot").glob("*/task_file.py"))


def test_the_kinds_are_the_registrys_and_each_is_one_package():
    from robot.registry import KINDS

    assert _kinds() == sorted(KINDS) and _kinds()
    for kind, entry in KINDS.items():
        assert entry.task == f"robot.{kind}.task_file:parse_task"
        assert (ROOT / "robot" / kind / "task.py").is_file()
    assert not sorted(k for k in _kinds() if (ROOT / "robot" / "tasks" / f"{k}.py").exists())


def test_the_loader_imports_no_kind_and_the_kinds_import_no_other_kind():
    """``robot.tasks`` (the loader and what the kinds share) reaches a kind only through the registry's
    names, so no import runs from a kind into ``robot.tasks`` and back; a kind imports no other kind."""
    graph, kinds = _graph(), _kinds()

    def kind_of(module: str) -> str | None:
        parts = module.split(".")
        return parts[1] if len(parts) > 1 and parts[0] == "robot" and parts[1] in kinds else None

    back = sorted((m, t) for m, ts in graph.items() if m.startswith(("robot.tasks.", "robot.registry"))
                  or m == "robot.tasks" for t in ts if kind_of(t))
    assert not back, f"imports of a kind from the loader: {back}"
    across = sorted((m, t) for m, ts in graph.items() if kind_of(m) for t in ts if kind_of(t) not in (None, kind_of(m)))
    assert not across, f"imports between kinds: {across}"


def test_no_python_file_is_over_400_lines():
    files = [p for p in ROOT.rglob("*.py") if not any(part.startswith(".") for part in p.relative_to(ROOT).parts)]
    lengths = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines()) for p in files}
    assert len(lengths) > 100
    long = sorted(f"{f} ({n} lines)" for f, n in lengths.items() if n > 400)
    assert not long, "files over 400 lines: " + ", ".join(long)
