"""A stage imports only the stages before it (read from the source with ``ast``, so that
an import inside a function counts as much as one at the top).

Stages in order: world, mocap, vision, fitness, swarm, evaluate, start, track, runs, net (``swarmcap.net``,
the cluster), lab, export, calibrate, live, app. ``swarmcap/__init__.py``, the public facade,
may import any of them.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("world", "mocap", "vision", "fitness", "swarm", "evaluate", "start", "track", "runs", "net", "lab", "export", "calibrate", "live", "app")
#: stages that must never import the cluster code
BEFORE_NET = STAGES[:STAGES.index("net")]


def _modules():
    """(stage, dotted module name, path) of every module of the stages."""
    for path in sorted((ROOT / "engine").rglob("*.py")):
        rel = path.relative_to(ROOT / "engine")
        if len(rel.parts) < 2 or rel.parts[0] not in STAGES:
            continue
        yield rel.parts[0], "swarmcap." + ".".join(rel.with_suffix("").parts), path
    for path in sorted((ROOT / "net").rglob("*.py")):
        rel = path.relative_to(ROOT / "net")
        yield "net", "swarmcap.net." + ".".join(rel.with_suffix("").parts), path


def imported(module: str, path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out |= _names(module, path, node)
    return out


def _stage_of(name: str) -> str | None:
    parts = name.split(".")
    if len(parts) >= 2 and parts[0] == "swarmcap" and parts[1] in STAGES:
        return parts[1]
    return None


def test_the_import_resolver_sees_relative_and_nested_imports(tmp_path):
    f = tmp_path / "mod.py"
    f.write_text("from ..net import coordinator\ndef g():\n    from swarmcap.net.worker import main\n")
    got = imported("swarmcap.track.mod", f)
    assert "swarmcap.net" in got and "swarmcap.net.worker" in got


@pytest.mark.parametrize("stage", STAGES)
def test_a_stage_imports_only_the_stages_before_it(stage):
    order = {s: i for i, s in enumerate(STAGES)}
    bad = []
    for s, module, path in _modules():
        if s != stage:
            continue
        for name in imported(module, path):
            target = _stage_of(name)
            if target is not None and order[target] > order[stage]:
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(sorted(set(bad)))


def test_no_stage_before_net_imports_the_cluster():
    bad = [f"{path.relative_to(ROOT)} imports {name}" for s, module, path in _modules() if s in BEFORE_NET
           for name in imported(module, path) if _stage_of(name) == "net"]
    assert not bad, "\n".join(sorted(set(bad)))


def _import_graph():
    """(top-level edges, edges of imports inside functions) between swarmcap modules."""
    modules = {module: path for _, module, path in _modules()}
    modules = {m.removesuffix(".__init__"): p for m, p in modules.items()}
    top, inner = {m: set() for m in modules}, {m: set() for m in modules}
    for module, path in modules.items():
        dotted = module + (".__init__" if path.name == "__init__.py" else "")
        tree = ast.parse(path.read_text(), str(path))
        nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            names = _names(dotted, path, node)
            hits = {n for n in names if n in modules and n != module}
            (inner if id(node) in nested else top)[module] |= hits
    return top, inner


def _names(module: str, path: Path, node) -> set[str]:
    package = module.rsplit(".", 1)[0] if path.name != "__init__.py" else module.removesuffix(".__init__")
    if isinstance(node, ast.Import):
        return {a.name for a in node.names}
    if node.level:
        base = package.split(".")
        base = base[:len(base) - node.level + 1]
        name = ".".join(base + ([node.module] if node.module else []))
    else:
        name = node.module or ""
    return {name} | {f"{name}.{a.name}" for a in node.names}


def _reaches(graph, start, goal) -> bool:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m == goal:
            return True
        if m not in seen:
            seen.add(m)
            todo += graph.get(m, ())
    return False


def test_no_import_inside_a_function_hides_a_circle():
    """An import inside a function is for a slow or optional dependency, never to break a
    circle: moved to the top of its module, it would not close one."""
    top, inner = _import_graph()
    hidden = sorted(f"{a} imports {b} inside a function, and {b} imports {a}"
                    for a, targets in inner.items() for b in targets if _reaches(top, b, a))
    assert not hidden, "\n".join(hidden)


def test_the_circle_check_sees_a_hidden_circle(tmp_path, monkeypatch):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("from . import b\n")
    b.write_text("def f():\n    from . import a\n")
    monkeypatch.setattr(__import__(__name__), "_modules",
                        lambda: iter([("world", "swarmcap.world.a", a), ("world", "swarmcap.world.b", b)]))
    with pytest.raises(AssertionError, match="swarmcap.world.b imports swarmcap.world.a inside a function"):
        test_no_import_inside_a_function_hides_a_circle()


def test_the_numpy_oracle_is_for_tests_and_benchmarks_only():
    """``swarmcap.fitness.oracle`` (per-pixel numpy, slow) is the kernels' reference: only the
    lab's test scenes use it inside the package, never the per-frame path."""
    allowed = {"swarmcap.fitness.oracle", "swarmcap.lab.model_scenes"}
    users = sorted(f"{path.relative_to(ROOT)}" for _, module, path in _modules()
                   if module not in allowed and any(n.startswith("swarmcap.fitness.oracle")
                                                    for n in imported(module, path)))
    assert not users, "the oracle is imported by " + ", ".join(users)
