"""The import graph of ``actfovea_replay`` and the rules it must keep (docs/architecture.md).

Every ``import`` and ``from ... import`` counts, also those inside functions and under
``TYPE_CHECKING``: hiding an import does not change which module needs which. A *unit* is a
subpackage (``monitor``) or a top-level module (``config``); each unit sits in one layer of
:data:`LAYERS`, and a unit may import units of its own layer or of a layer below.

``python tests/import_layers.py`` prints the number of imports between layers and between
units, and every rule the package breaks (the figures of the closing note of issue 24).
"""

from __future__ import annotations

import ast
import sys
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "actfovea_replay"
PACKAGE_DIR = Path(__file__).resolve().parent.parent / PACKAGE

#: The layers from the bottom up, each with its units.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "foundation",
        (
            "",  # the package's own __init__ (__version__)
            "_optional",
            "arrow_columns",
            "assets",
            "atomic",
            "bounds",
            "errors",
            "jsonready",
            "schemas",
            "textfiles",
        ),
    ),
    ("model", ("model",)),
    ("kinematics", ("kinematics",)),
    ("settings", ("settings",)),
    ("config", ("config",)),
    ("monitor", ("monitor",)),
    ("safeguard, ingest, report", ("safeguard", "ingest", "report", "config_schema")),
    ("policy, sim, disturb, viz, regress", ("policy", "sim", "disturb", "viz", "regress")),
    ("commands", ("commands",)),
    ("entry points", ("cli", "samples", "pytest_plugin")),
)


@dataclass(frozen=True, slots=True)
class Import:
    """One imported name (or module): ``source`` needs ``target``."""

    source: str
    target: str
    name: str | None  # the name of ``from target import name``; None for ``import target``
    line: int


def module_name(path: Path, root: Path) -> str:
    """``root/pkg/a/b.py`` -> ``pkg.a.b``; a package's ``__init__.py`` is the package."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(source: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = source.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def read_imports(root: Path = PACKAGE_DIR) -> tuple[set[str], list[Import]]:
    """The modules under ``root`` and every import among them, at any depth of the code."""
    package = root.name
    modules: dict[str, Path] = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    imports: list[Import] = []
    for source, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imports.extend(
                    Import(source, alias.name, None, node.lineno)
                    for alias in node.names
                    if alias.name.split(".")[0] == package
                )
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(source, is_package, node)
                if target.split(".")[0] != package:
                    continue
                for alias in node.names:
                    # `from pkg import sub` imports the module pkg.sub, not a name of pkg.
                    submodule = f"{target}.{alias.name}"
                    if submodule in modules:
                        imports.append(Import(source, submodule, None, node.lineno))
                    else:
                        imports.append(Import(source, target, alias.name, node.lineno))
    return set(modules), imports


def unit_of(module: str) -> str:
    """The unit of a module: ``actfovea_replay.monitor.core`` -> ``monitor``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def layer_index(layers: Iterable[tuple[str, tuple[str, ...]]] = LAYERS) -> dict[str, int]:
    return {unit: rank for rank, (_, units) in enumerate(layers) for unit in units}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _cycles(edges: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = counter
                    counter += 1
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(sorted(edges.get(succ, ())))))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        components.append(sorted(component))
    return sorted(components)


def violations(
    root: Path = PACKAGE_DIR,
    layers: tuple[tuple[str, tuple[str, ...]], ...] = LAYERS,
) -> list[str]:
    """Every rule the package under ``root`` breaks, one line each; empty when it keeps them."""
    modules, imports = read_imports(root)
    rank = layer_index(layers)
    problems: list[str] = []
    upward: set[tuple[str, str]] = set()
    unit_edges: dict[str, set[str]] = {}
    module_edges: dict[str, set[str]] = {}
    for imp in imports:
        where = f"{imp.source}:{imp.line}"
        source_unit, target_unit = unit_of(imp.source), unit_of(imp.target)
        if imp.target not in modules:
            problems.append(f"{where} imports {imp.target}, which is not a module")
            continue
        for unit in (source_unit, target_unit):
            if unit not in rank:
                problems.append(f"{where}: unit {unit!r} is in no layer")
        if imp.name is not None and _is_private(imp.name) and imp.source != imp.target:
            problems.append(f"{where} imports the private name {imp.name} of {imp.target}")
        if imp.source != imp.target:
            module_edges.setdefault(imp.source, set()).add(imp.target)
        if source_unit == target_unit or source_unit not in rank or target_unit not in rank:
            continue
        unit_edges.setdefault(source_unit, set()).add(target_unit)
        if rank[target_unit] > rank[source_unit] and (imp.source, imp.target) not in upward:
            upward.add((imp.source, imp.target))
            problems.append(
                f"{where} imports {imp.target}: layer {layers[rank[target_unit]][0]!r} is above "
                f"{layers[rank[source_unit]][0]!r}"
            )
    problems += [f"import cycle between units: {' <-> '.join(c)}" for c in _cycles(unit_edges)]
    problems += [f"import cycle between modules: {' <-> '.join(c)}" for c in _cycles(module_edges)]
    return problems


def import_counts(
    root: Path = PACKAGE_DIR,
) -> tuple[Counter[tuple[str, str]], Counter[tuple[str, str]]]:
    """Imports (importing module, imported module) between layers and between units."""
    _, imports = read_imports(root)
    rank = layer_index()
    pairs = {(i.source, i.target) for i in imports if unit_of(i.source) != unit_of(i.target)}
    between_layers: Counter[tuple[str, str]] = Counter()
    between_units: Counter[tuple[str, str]] = Counter()
    for source, target in pairs:
        s, t = unit_of(source), unit_of(target)
        between_units[(s or "__init__", t or "__init__")] += 1
        if s in rank and t in rank and rank[s] != rank[t]:
            between_layers[(LAYERS[rank[s]][0], LAYERS[rank[t]][0])] += 1
    return between_layers, between_units


def main(argv: list[str]) -> int:
    root = Path(argv[0]) if argv else PACKAGE_DIR
    between_layers, between_units = import_counts(root)
    rank = {name: i for i, (name, _) in enumerate(LAYERS)}
    print("imports (module pairs) between layers, importer -> imported:")
    for (s, t), n in sorted(
        between_layers.items(), key=lambda kv: (-rank[kv[0][0]], rank[kv[0][1]])
    ):
        mark = "   UPWARD" if rank[t] > rank[s] else ""
        print(f"  {n:4d}  {s} -> {t}{mark}")
    print(f"  {sum(between_layers.values()):4d}  in all")
    print("imports (module pairs) between units:")
    for (s, t), n in sorted(between_units.items()):
        print(f"  {n:4d}  {s} -> {t}")
    problems = violations(root)
    print(f"rules broken: {len(problems)}")
    for line in problems:
        print(f"  {line}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
