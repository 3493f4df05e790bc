"""The import graph of the package and its check against the layer map of docs/architecture.md.

    python scripts/import_graph.py            # edges between units, cycles, upward imports
    python scripts/import_graph.py --modules  # the edges between modules as well

Every ``import`` and ``from ... import`` of ``ibsolver`` or ``postprocess`` is read with
:mod:`ast` from the source, wherever it stands (module level, inside a function, under
``if TYPE_CHECKING``): an import deferred into a function is still a dependency. Nothing is
imported. A *unit* is a row entry of the layer table: a module (``ibsolver/params.py``) or a
package (``ibsolver/fluids/``, every module under it). tests/test_layers.py enforces the map.
"""
from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("ibsolver", "postprocess")
DOC = ROOT / "docs" / "architecture.md"
#: the heading of the layer table in docs/architecture.md
LAYER_HEADING = "## Layers: who may import whom"


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """Dotted module name -> source file, for every .py file of the packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The module a dotted name refers to: itself, or the longest module prefix of it (an
    attribute of a module: ``ibsolver.fluids.make_solver`` -> ``ibsolver.fluids``)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules that ``module`` (source ``path``) imports, anywhere in its source."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:              # relative: from the package holding this module
                pkg = module.split(".")[: len(module.split(".")) - node.level + (1 if is_pkg else 0)]
                base = ".".join(pkg + ([base] if base else []))
            # "from a import b" imports module a.b when there is one, else a name of a
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for n in names:
            target = _resolve(n, modules)
            if target is not None and target != module:
                found.add(target)
    return found


def module_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the package modules it imports."""
    modules = module_files(root)
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The cycles of a directed graph: its strongly connected components of more than one node
    (mutual reachability; the graphs here have ~100 nodes)."""
    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for m in graph.get(todo.pop(), ()):
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        return seen

    reachable = {n: reach(n) for n in graph}
    comps, done = [], set()
    for n in sorted(graph):
        if n in done:
            continue
        comp = sorted({n} | {m for m in reachable[n] if n in reachable.get(m, ())})
        done.update(comp)
        if len(comp) > 1:
            comps.append(comp)
    return comps


def read_layers(doc: Path = DOC, root: Path = ROOT) -> tuple[dict[str, int], list[tuple[str, str]]]:
    """The layer map of docs/architecture.md: unit (a repository path, ``ibsolver/params.py`` or
    ``ibsolver/fluids/``) -> layer number, and the pairs of units kept apart (lines "- `A` and
    `B` never import each other"). Raises ValueError if the table is missing or empty, a unit
    is listed twice or is not a module or package of the repository."""
    text = doc.read_text(encoding="utf-8")
    if LAYER_HEADING not in text:
        raise ValueError(f"{doc}: no section {LAYER_HEADING!r}")
    section = text.split(LAYER_HEADING, 1)[1].split("\n## ", 1)[0]
    layers: dict[str, int] = {}
    apart: list[tuple[str, str]] = []

    def known(unit: str) -> str:
        if not (unit.endswith("/") or unit.endswith(".py")) or not (root / unit).exists():
            raise ValueError(f"{doc}: layer map: {unit!r} is not a module or package path of "
                             "the repository")
        return unit

    for line in section.splitlines():
        line = line.strip()
        row = re.fullmatch(r"\|\s*(\d+)\s*\|(.*?)\|.*\|", line)
        if row is not None:
            for unit in re.findall(r"`([^`]+)`", row.group(2)):
                if unit in layers:
                    raise ValueError(f"{doc}: layer map: {unit} listed twice")
                layers[known(unit)] = int(row.group(1))
        pair = re.fullmatch(r"- `([^`]+)` and `([^`]+)` never import each other", line)
        if pair is not None:
            apart.append((known(pair.group(1)), known(pair.group(2))))
    if not layers:
        raise ValueError(f"{doc}: section {LAYER_HEADING!r} has no layer rows")
    return layers, apart


def unit_of(module: str, layers: dict[str, int], modules: dict[str, Path],
            root: Path = ROOT) -> str | None:
    """The unit of the layer map that holds ``module`` (the deepest one), None if none does."""
    rel = modules[module].relative_to(root).as_posix()
    best = None
    for unit in layers:
        if (rel == unit or (unit.endswith("/") and rel.startswith(unit))) and \
                (best is None or len(unit) > len(best)):
            best = unit
    return best


def unit_graph(graph: dict[str, set[str]], units: dict[str, str]) -> dict[str, set[str]]:
    """The module graph with each module replaced by its unit (edges within a unit dropped)."""
    out: dict[str, set[str]] = {u: set() for u in units.values()}
    for m, targets in graph.items():
        out[units[m]].update(units[t] for t in targets if units[t] != units[m])
    return out


def check(root: Path = ROOT, doc: Path = DOC) -> dict[str, list]:
    """The layer map's breaches, each a list: ``unmapped`` (modules in no unit), ``upward``
    and ``sideways`` (importer, its layer, imported, its layer: to a higher layer, or to
    another unit of the same layer), ``apart`` (importer, imported: a pair kept apart),
    ``unit_cycles`` and ``module_cycles`` (the modules or units of each cycle)."""
    modules = module_files(root)
    layers, apart = read_layers(doc, root)
    graph = module_graph(root)
    units = {m: unit_of(m, layers, modules, root) for m in modules}
    found: dict[str, list] = {k: [] for k in ("unmapped", "upward", "sideways", "apart",
                                              "unit_cycles", "module_cycles")}
    found["unmapped"] = sorted(m for m, u in units.items() if u is None)
    if found["unmapped"]:
        return found
    kept = {frozenset(p) for p in apart}
    for a, targets in sorted(graph.items()):
        for b in sorted(targets):
            ua, ub = units[a], units[b]
            if ua == ub:
                continue
            la, lb = layers[ua], layers[ub]
            if lb > la:
                found["upward"].append((a, la, b, lb))
            elif lb == la:
                found["sideways"].append((a, la, b, lb))
            if frozenset((ua, ub)) in kept:
                found["apart"].append((a, b))
    found["unit_cycles"] = strongly_connected(unit_graph(graph, units))
    found["module_cycles"] = strongly_connected(graph)
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--modules", action="store_true", help="print the module edges too")
    args = ap.parse_args(argv)
    graph = module_graph()
    if args.modules:
        for m in sorted(graph):
            print(f"{m} -> {', '.join(sorted(graph[m])) or '-'}")
    print(f"{len(graph)} modules, {sum(len(v) for v in graph.values())} import edges")
    for comp in strongly_connected(graph):
        print("module cycle:", " <-> ".join(comp))
    try:
        found = check()
    except ValueError as exc:
        print(f"layer map: {exc}")
        return 1
    for m in found["unmapped"]:
        print(f"in no unit of the layer map: {m}")
    for kind in ("upward", "sideways"):
        for a, la, b, lb in found[kind]:
            print(f"{kind}: {a} (layer {la}) imports {b} (layer {lb})")
    for a, b in found["apart"]:
        print(f"kept apart: {a} imports {b}")
    for comp in found["unit_cycles"]:
        print("unit cycle:", " <-> ".join(comp))
    return 1 if any(found.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
