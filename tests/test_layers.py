"""The layer map of docs/architecture.md holds: every import of ibsolver/ and postprocess/, read
with ast (scripts/import_graph.py), goes downward, and nothing imports round in a circle."""
from __future__ import annotations

import importlib.util
import shutil
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "scripts" / "import_graph.py")
graph = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(graph)


def _breaches(found: dict[str, list]) -> str:
    return "\n".join(f"{kind}: {item}" for kind, items in found.items() for item in items)


def test_the_package_keeps_the_layer_map():
    found = graph.check()
    assert not any(found.values()), "docs/architecture.md's layer map is broken:\n" + _breaches(found)


def test_the_map_names_the_packages_and_the_modules_that_matter():
    layers, apart = graph.read_layers()
    # the order the issue asked for: configuration below the structures that read it, the
    # driver below the case types that run it, physics below the files
    assert layers["ibsolver/params.py"] < layers["ibsolver/structures/"]
    assert layers["ibsolver/driver.py"] < layers["ibsolver/cases/"]
    for physics in ("ibsolver/structures/", "ibsolver/fluids/", "ibsolver/implicit.py"):
        assert layers[physics] < layers["ibsolver/io/"]
    assert ("ibsolver/structures/", "ibsolver/fluids/") in apart


def _tree(root: Path, files: dict[str, str], table: str) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    doc = root / "docs" / "architecture.md"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(f"# A\n\n{graph.LAYER_HEADING}\n\n| layer | units | what |\n|---|---|---|\n"
                   f"{textwrap.dedent(table)}\n## Next\n\n| 9 | `ibsolver/top.py` | not read |\n")
    return doc


def test_the_checker_finds_each_kind_of_breach(tmp_path):
    files = {
        "ibsolver/__init__.py": "",
        "ibsolver/low.py": "def f():\n    from ibsolver.top import g   # deferred, still upward\n",
        "ibsolver/top.py": "import ibsolver.low\nfrom ibsolver import side\n",
        "ibsolver/side.py": "from ibsolver.pkg import b\n",
        "ibsolver/pkg/__init__.py": "",
        "ibsolver/pkg/a.py": "from . import b\n",                      # relative, inside the unit
        "ibsolver/pkg/b.py": "from ibsolver.pkg.a import x\nimport numpy\n",
        "postprocess/__init__.py": "from ibsolver.low import f\n",
    }
    doc = _tree(tmp_path, files, """\
        | 3 | `ibsolver/top.py`, `postprocess/` | top |
        | 2 | `ibsolver/side.py`, `ibsolver/pkg/` | middle |
        | 1 | `ibsolver/low.py`, `ibsolver/__init__.py` | bottom |

        - `ibsolver/side.py` and `ibsolver/pkg/` never import each other
        """)
    found = graph.check(tmp_path, doc)
    assert found["unmapped"] == []
    assert found["upward"] == [("ibsolver.low", 1, "ibsolver.top", 3)]
    assert found["sideways"] == [("ibsolver.side", 2, "ibsolver.pkg.b", 2)]
    assert found["apart"] == [("ibsolver.side", "ibsolver.pkg.b")]
    assert found["unit_cycles"] == [["ibsolver/low.py", "ibsolver/top.py"]]
    assert found["module_cycles"] == [["ibsolver.low", "ibsolver.top"],
                                      ["ibsolver.pkg.a", "ibsolver.pkg.b"]]


def test_a_module_in_no_row_is_reported(tmp_path):
    doc = _tree(tmp_path, {"ibsolver/__init__.py": "", "ibsolver/new.py": "", "postprocess/__init__.py": ""},
                "| 1 | `ibsolver/__init__.py`, `postprocess/` | all |\n")
    assert graph.check(tmp_path, doc)["unmapped"] == ["ibsolver.new"]


@pytest.mark.parametrize("row, why", [
    ("| 1 | `ibsolver/gone.py` | x |\n", "not a module or package"),
    ("| 1 | `ibsolver/__init__.py` | x |\n| 2 | `ibsolver/__init__.py` | y |\n", "listed twice"),
    ("no rows\n", "no layer rows"),
])
def test_a_broken_map_is_refused(tmp_path, row, why):
    doc = _tree(tmp_path, {"ibsolver/__init__.py": "", "postprocess/__init__.py": ""}, row)
    with pytest.raises(ValueError, match=why):
        graph.read_layers(doc, tmp_path)


@pytest.mark.parametrize("where, line, kind", [
    # a rod that reads the driver: upward, and a cycle driver -> structures -> driver
    ("ibsolver/structures/rod.py", "    from ibsolver.driver import drive\n", "upward"),
    # params reading the structures again: the cycle this map was made to end
    ("ibsolver/params.py", "    from ibsolver.structures import motor\n", "upward"),
    # a fluid solver that knows what a rod is
    ("ibsolver/fluids/stokeslet.py", "    from ibsolver.structures import rod\n", "apart"),
    # the simulation writing files itself
    ("ibsolver/simulation.py", "    from ibsolver.io import hdf5\n", "sideways"),
])
def test_a_new_bad_import_in_the_package_fails(tmp_path, where, line, kind):
    for pkg in graph.PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "docs").mkdir()
    shutil.copy(graph.DOC, tmp_path / "docs" / "architecture.md")
    doc = tmp_path / "docs" / "architecture.md"
    assert not any(graph.check(tmp_path, doc).values())         # the copy is clean
    with open(tmp_path / where, "a", encoding="utf-8") as fh:
        fh.write("\n\ndef _added():\n" + line)
    found = graph.check(tmp_path, doc)
    assert found[kind], _breaches(found)
