"""The layering the architecture page promises: imports point baselines -> odv_env -> ilc, no cycles,
and no module of the three packages over 450 lines."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"ilc": 0, "odv_env": 1, "baselines": 2}
MAX_LINES = 450
KNOWN_LONG: set[str] = set()
"""Still over the limit, to be split when the work on them (throughput, benchmark v2) has landed."""


def _modules() -> dict[str, Path]:
    modules = {}
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path
    return modules


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module-level imports (function-level ones are deliberate late imports) between our modules."""
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.parse(path.read_text()).body:
            for n in node.body if isinstance(node, ast.If) else [node]:
                if isinstance(n, ast.ImportFrom):
                    parts = package.split(".")
                    target = n.module or "" if not n.level else ".".join(
                        parts[: len(parts) - n.level + 1] + ([n.module] if n.module else []))
                    deps |= {f"{target}.{a.name}" if f"{target}.{a.name}" in modules else target for a in n.names}
                elif isinstance(n, ast.Import):
                    deps |= {a.name for a in n.names}
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_imports_point_down_the_layers_and_form_no_cycle() -> None:
    graph = _graph(_modules())
    upward = [(m, d) for m, ds in graph.items() for d in ds if LAYERS[d.split(".")[0]] > LAYERS[m.split(".")[0]]]
    assert upward == []
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for dep in graph[module]:
            assert state.get(dep) != 1, f"import cycle: {' -> '.join(path + [module, dep])}"
            if dep not in state:
                visit(dep, path + [module])
        state[module] = 2

    for module in graph:
        if module not in state:
            visit(module, [])


def test_no_module_is_over_450_lines() -> None:
    long = {name: n for name, path in _modules().items() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert set(long) <= KNOWN_LONG, f"split these modules: {long}"
