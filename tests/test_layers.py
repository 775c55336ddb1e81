"""The layout's rules, checked on the source: every import goes down the layers (dataset < sim <
env < recording < cli in objnav_data; objnav_data < objnav_train < viewers), no module imports
itself back through a cycle, and no private name is imported across modules."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("objnav_data", "objnav_train", "viewers")
# a module may import from its own layer and the ones before it
LAYERS = ["objnav_data.errors", "objnav_data.output_paths", "objnav_data.typed_config", "objnav_data.ray_cluster",
          "objnav_data.dataset", "objnav_data.sim",
          "objnav_data.env", "objnav_data.recording", "objnav_data.cli", "objnav_train", "viewers"]


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            out[name] = path
    return out


def imports(name: str, path: Path) -> list[tuple[str, list[str]]]:
    """(module imported, names taken from it) for every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            out.append((base, [a.name for a in node.names]))
    return [(m, n) for m, n in out if m.split(".")[0] in PACKAGES]


def layer(module: str) -> int:
    matches = [i for i, prefix in enumerate(LAYERS) if module == prefix or module.startswith(prefix + ".")]
    return max(matches) if matches else -1


def test_imports_go_down_the_layers():
    bad = []
    for name, path in modules().items():
        if name == "objnav_data":
            continue
        mine = layer(name)
        for target, _ in imports(name, path):
            if target == "objnav_data":
                continue  # the package's own __init__ (its version)
            if layer(target) > mine:
                bad.append(f"{name} imports {target}")
    assert not bad, bad


def test_no_import_cycles():
    mods = modules()
    graph = {}
    for name, path in mods.items():
        deps = set()
        for target, names in imports(name, path):
            for candidate in [f"{target}.{n}" for n in names] + [target]:
                if candidate in mods and candidate != name:
                    deps.add(candidate)
                    break
        graph[name] = deps
    state: dict[str, int] = {}
    cycles = []

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for d in graph[n]:
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d] if d in stack else [n, d])
            elif d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n, [n])
    # a package's __init__ re-exporting its own submodules is not a cycle of meaning
    real = [c for c in cycles if not any(a.startswith(b + ".") or b.startswith(a + ".") for a, b in zip(c, c[1:]))]
    assert not real, real


def test_no_private_names_imported_across_modules():
    bad = [f"{name} imports {n} from {target}" for name, path in modules().items()
           for target, names in imports(name, path) for n in names if n.startswith("_") and n != "__version__"]
    assert not bad, bad
