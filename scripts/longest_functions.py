"""Print the longest functions of a tree (lines from ``def`` to the function's last line),
for the record of a restructuring: ``python scripts/longest_functions.py [ROOT] [--most N]``.

Reads ``ibsolver/`` and ``postprocess/`` below ROOT (default: the repository) with ``ast``;
a method is named ``Class.method``, a nested function ``outer.inner``."""
from __future__ import annotations

import argparse
import ast
from pathlib import Path

PACKAGES = ("ibsolver", "postprocess")


def function_lengths(root: Path) -> list[tuple[int, str]]:
    """(lines, "path:qualified name") of every function and method below ``root``'s packages."""
    found: list[tuple[int, str]] = []

    def walk(node: ast.AST, prefix: str, path: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                found.append((child.end_lineno - child.lineno + 1, f"{path}:{name}"))
                walk(child, name + ".", path)
            elif isinstance(child, ast.ClassDef):
                walk(child, prefix + child.name + ".", path)

    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            walk(ast.parse(f.read_text(encoding="utf-8")), "", str(f.relative_to(root)))
    return sorted(found, reverse=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", nargs="?", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--most", type=int, default=10)
    args = ap.parse_args()
    found = function_lengths(Path(args.root))
    for n, name in found[:args.most]:
        print(f"{n:5d}  {name}")
    print(f"{len(found)} functions; {sum(n > 60 for n, _ in found)} longer than 60 lines")


if __name__ == "__main__":
    main()
