"""The package is laid out like the vehicle's block diagram and imports only downward.

Module-level imports decide what loads with what (and where a cycle would bite); imports inside
functions are the allowed way up (the result object's ``.plot()`` imports ``analysis`` when
called).
"""

import ast
from pathlib import Path

import quadnav

PKG = Path(quadnav.__file__).resolve().parent
GROUND = {
    "frames",
    "_jit",
    "bundles",
    "validation",
    "progress",
    "interrupts",
    "noise",
    "fileio",
    "plugins",  # components registered from outside the package (quadnav.plugins)
}
#: What each block may import at module level, besides the ground floor.
ALLOWED = {
    "vehicle": set(),
    "sensors": {"vehicle"},
    "control": {"vehicle"},
    "navigation": {"vehicle", "sensors"},
    "sim": {"vehicle", "sensors", "control", "navigation"},
    "analysis": {"vehicle", "sensors", "control", "navigation", "sim"},
    "campaigns": {"vehicle", "sensors", "control", "navigation", "sim", "analysis"},
    "cli": {
        "vehicle",
        "sensors",
        "control",
        "navigation",
        "sim",
        "analysis",
        "campaigns",
        "logs",
        "playback",
        "telemetry",
    },
    "gym": {"vehicle", "sensors", "control", "navigation", "sim"},
    "telemetry": {"vehicle", "sensors", "control", "navigation", "sim"},
    # flight logs in (readers) and out (the ULog writer)
    "logs": {"vehicle", "sensors", "control", "navigation", "sim", "telemetry"},
    # the estimators run open loop on a log's sensors
    "playback": {
        "vehicle",
        "sensors",
        "control",
        "navigation",
        "sim",
        "analysis",
        "logs",
        "telemetry",
    },
}


def _block(parts: list[str]) -> str:
    return parts[0] if parts else ""


def _module_level_targets(path: Path) -> list[list[str]]:
    rel = path.relative_to(PKG).with_suffix("").parts
    package = list(rel[:-1]) if rel[-1] != "__init__" else list(rel[:-1])
    out = []
    for node in ast.parse(path.read_text()).body:  # top level only
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            target = base + (node.module.split(".") if node.module else [])
            if not node.module:  # "from . import x": each name is a module of base
                out.extend(base + [a.name] for a in node.names)
            else:
                out.append(target)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("quadnav."):
            out.append(node.module.split(".")[1:])
    return out


def test_blocks_are_subpackages():
    for block in ALLOWED:
        assert (PKG / block / "__init__.py").is_file(), block
    flat = {p.stem for p in PKG.glob("*.py")} - {"__init__", "__main__"}
    assert flat <= GROUND, f"modules outside the blocks: {sorted(flat - GROUND)}"


def test_imports_point_down_the_diagram():
    bad = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).parts
        here = rel[0] if len(rel) > 1 else path.stem
        if here in ("__init__", "__main__"):
            continue  # the package's front door imports the whole building
        for target in _module_level_targets(path):
            there = _block(target)
            if there in ("", here) or there in GROUND:
                continue
            if not (PKG / there).is_dir():
                continue  # a name from the package root, e.g. ``__version__``
            if here in GROUND:
                bad.append(f"{path.relative_to(PKG)} -> {'.'.join(target)} (ground floor)")
            elif there not in ALLOWED.get(here, set()):
                bad.append(f"{path.relative_to(PKG)} -> {'.'.join(target)}")
    assert not bad, "imports against the diagram:\n" + "\n".join(sorted(bad))


#: Functions still over the limit, each with the issue that shortens it. A new long function
#: fails the test below; shortening one of these makes it fail too, until it leaves the list.
LONG_FUNCTIONS: dict[str, str] = {}
MAX_FUNCTION_LINES = 120


def test_functions_fit_on_a_screen_or_two():
    long = {}
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(PKG).as_posix()}:{node.name}"] = n
    assert set(long) == set(LONG_FUNCTIONS), f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def _module_file(target: list[str]) -> Path | None:
    """The package file a module-level import target loads: the module, the package's
    ``__init__``, or (for a name imported from a module) that module."""
    for parts in (target, target[:-1]):
        if not parts:
            return None
        if (PKG.joinpath(*parts[:-1]) / f"{parts[-1]}.py").is_file():
            return PKG.joinpath(*parts[:-1]) / f"{parts[-1]}.py"
        if (PKG.joinpath(*parts) / "__init__.py").is_file():
            return PKG.joinpath(*parts) / "__init__.py"
    return None


#: Cycles still there, each with the issue that removes it. A new cycle fails the test below;
#: removing one of these makes it fail too, until it leaves the list.
KNOWN_CYCLES: dict = {}


def test_no_module_imports_itself_around_a_circle():
    """No cycle among the modules' top-level imports (``sim/compiling`` and ``sim/loop``,
    ``sim/results`` and ``analysis``, ...): an import inside a function is the way back up.
    A cycle works only while the import order happens to suit it."""
    graph: dict[Path, set[Path]] = {}
    for path in PKG.rglob("*.py"):
        deps = {_module_file(t) for t in _module_level_targets(path)}
        graph[path] = {d for d in deps if d is not None and d != path}
    # Tarjan's strongly connected components, iteratively.
    index: dict[Path, int] = {}
    low: dict[Path, int] = {}
    stack: list[Path] = []
    on_stack: set[Path] = set()
    cycles = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    cycles.append(tuple(sorted(p.relative_to(PKG).as_posix() for p in comp)))
    assert set(cycles) == set(KNOWN_CYCLES), f"import cycles: {cycles}"


def test_the_loop_takes_a_record_per_role_not_a_flat_argument_list():
    """The compiled loop's signature fits on a line: the constants (one record per block),
    the run's inputs, the state it changes and the ticks to run; each record built by
    keyword in one place (sim.loop.kernel_call)."""
    import ast
    import inspect

    from quadnav.sim import loop
    from quadnav.sim.loop import LoopConsts, LoopState, _make_kernel

    kernel = _make_kernel("paper", False, False, False, False, "pid", decorate=lambda f: f)
    assert list(inspect.signature(kernel).parameters) == ["c", "inp", "s", "n_steps"]
    assert len(LoopConsts._fields) <= 10 and len(LoopState._fields) <= 10
    calls = [
        node
        for node in ast.walk(ast.parse(inspect.getsource(loop.kernel_call)))
        if isinstance(node, ast.Call)
        and getattr(node.func, "id", "") in ("LoopConsts", "LoopState")
    ]
    assert len(calls) == 2 and all(not c.args and c.keywords for c in calls)
