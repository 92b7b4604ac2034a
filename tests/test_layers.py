"""The import layers: simulator < controllers < agents; no private names across modules; SB3 only where used."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("puma_impedance_env", "controllers", "agents")
#: what each package may import from the project (its own modules are always allowed)
ALLOWED = {
    "puma_impedance_env": set(),
    "controllers": {"puma_impedance_env"},
    "agents": {"puma_impedance_env", "controllers"},
}
#: the modules that use Stable-Baselines3 (the others must not import it, not even inside a function)
SB3_USERS = {
    "puma_impedance_env/sb3_vec_env.py",
    "puma_impedance_env/forms.py",  # (only to check SB3 VecEnv forms it is handed)
    "agents/residual_vec.py",
    "agents/policies.py",
    "agents/training.py",
    "agents/hyperparams.py",
    "agents/bench.py",
}


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """``(absolute module, imported names, line)`` of every import statement, nested ones included."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    if path.name == "__init__.py":
        package = ".".join(path.relative_to(ROOT).parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, [a.name for a in node.names], node.lineno))
    return out


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_layers_point_down(path: Path) -> None:
    top = path.relative_to(ROOT).parts[0]
    for module, _, line in _imports(path):
        head = module.split(".")[0]
        if head in PACKAGES and head != top:
            assert head in ALLOWED[top], f"{path.relative_to(ROOT)}:{line} imports {module} (a layer above {top})"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_names_across_modules(path: Path) -> None:
    own = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    for module, names, line in _imports(path):
        if module.split(".")[0] not in PACKAGES or module == own:
            continue
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        assert not private, f"{path.relative_to(ROOT)}:{line} imports private {private} from {module}"
        hidden = [p for p in module.split(".")[1:] if p.startswith("_") and not p.startswith("__")]
        same_package = module.split(".")[0] == own.split(".")[0]
        assert not hidden or same_package, f"{path.relative_to(ROOT)}:{line} imports the private module {module}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_stable_baselines3_only_where_used(path: Path) -> None:
    rel = str(path.relative_to(ROOT))
    uses = [line for module, _, line in _imports(path) if module.split(".")[0] == "stable_baselines3"]
    if rel not in SB3_USERS:
        assert not uses, f"{rel} imports stable_baselines3 (lines {uses}) but is not one of its users"


def test_importing_the_simulator_loads_neither_controllers_nor_agents_nor_sb3() -> None:
    import subprocess
    import sys

    code = (
        "import sys, gymnasium as gym, puma_impedance_env\n"
        "env = gym.make('PumaImpedance-v0'); env.reset(seed=0); gym.make_vec('PumaImpedance-v0', 2).reset(seed=0)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'controllers', 'agents', 'stable_baselines3', 'torch'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (type-checking and nested imports included; package faces left out)."""
    paths = {_module_name(p): p for p in _modules()}
    faces = {name for name, p in paths.items() if p.name == "__init__.py"}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        if name in faces:
            continue
        targets = set()
        for module, names, _ in _imports(path):
            for target in [f"{module}.{n}" for n in names] + [module]:
                if target in paths and target not in faces and target != name:
                    targets.add(target)
                    break
        graph[name] = targets
    return graph


def test_no_module_imports_back_into_a_module_that_imports_it() -> None:
    graph = _import_graph()
    state: dict[str, int] = {}  # 1 = on the path, 2 = done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycle = path[path.index(target) :] + [target]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target, path + [target])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert len(graph) > 40  # (the graph holds the project's modules)
