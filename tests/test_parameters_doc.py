"""docs/parameters.md is current: every field of every case-file table (ibsolver.params,
TABLE_OF) is documented in its table's section, and where the section lists a default it is the
one the code defines (the one place defaults live)."""
import dataclasses
import re
from pathlib import Path

import pytest

from ibsolver import params as P
from ibsolver.fluids.base import CASE_LEVEL, case_setting_names, registered, settings_class

DOC = (Path(__file__).resolve().parents[1] / "docs" / "parameters.md").read_text(encoding="utf-8")
# tables documented as prose or elsewhere in the page (not one row per field)
PROSE = {"SimulationParams"}


def _section(table: str) -> str:
    """The text of the sections whose heading names `[table]` (up to the next heading of the
    same or a higher level)."""
    parts = re.split(r"(?m)^(#{2,3} .*)$", DOC)
    out = []
    for head, body in zip(parts[1::2], parts[2::2]):
        if f"`[{table}]`" in head or f"`[{table}]" in head:
            out.append(body)
    return "\n".join(out)


def _rows(section: str, table: str) -> dict[str, str]:
    """field -> default cell, from rows `| `f` | default | ... |` or, in the run/output table,
    `| `[table]` | `f` | default | ... |` (the table cell blank on continuation rows)."""
    rows, current = {}, None
    for line in section.splitlines():
        if not line.startswith("| "):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0].startswith("`[") or (cells[0] == "" and len(cells) >= 4):
            if cells[0]:
                current = cells[0].split("`")[1].strip("[]")
            if current != table:
                continue
            names, default = cells[1], cells[2]
        else:
            names, default = cells[0], cells[1]
        for name in re.findall(r"`([a-z_0-9]+)`", names):
            rows[name] = default
    return rows


def _first_value(cell: str):
    """The leading value of a default cell: a number, a tuple of numbers, a quoted string or a
    boolean ('2.5 µm' -> 2.5, '**1.0e-3** g' -> 1e-3, '(−4, 0, −8) µm' -> (-4, 0, -8))."""
    c = cell.replace("**", "").replace("`", "").replace("−", "-").strip()
    m = re.match(r"[(\[]([^)\]]*)[)\]]", c)
    if m:
        return tuple(float(x) for x in m.group(1).split(","))
    m = re.match(r'"([^"]*)"', c)
    if m:
        return m.group(1)
    if c.split()[0] in ("true", "false"):
        return c.split()[0] == "true"
    m = re.match(r"[-+]?\d+(\.\d*)?(e[-+]?\d+)?", c)
    return float(m.group(0)) if m else None


CLASSES = [getattr(P, name) for name in P.TABLE_OF if name not in PROSE]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_field_documented_with_its_default(cls):
    table = P.TABLE_OF[cls.__name__]
    _check_documented(cls, table, [f.name for f in dataclasses.fields(cls)])


@pytest.mark.parametrize("backend", P.FLUID_BACKENDS)
def test_every_backend_table_documented_with_its_defaults(backend):
    """[fluid.stokeslet], [fluid.fft], [fluid.mac]: the settings a case may give there (the
    backend's settings class less eps, kernel, wall), each with the class's default."""
    _check_documented(settings_class(backend), f"fluid.{backend}", case_setting_names(backend))


def test_the_backend_tables_cover_every_backend():
    assert set(P.FLUID_BACKENDS) == set(registered())
    assert {f.name for f in dataclasses.fields(P.FluidParams)} >= set(P.FLUID_BACKENDS)
    assert set(P._CASE_LEVEL_HINT) == set(CASE_LEVEL)   # each refused key says where it goes


def _check_documented(cls, table, names):
    section = _section(table)
    assert section, f"docs/parameters.md has no section for [{table}] ({cls.__name__})"
    rows = _rows(section, table)
    for f in dataclasses.fields(cls):
        if f.name not in names:
            continue
        assert f"`{f.name}`" in section, f"[{table}] {f.name} is not documented"
        if f.name not in rows or f.default is dataclasses.MISSING:
            continue                               # prose, or a sub-table / factory default
        doc = _first_value(rows[f.name])
        code = f.default
        if code is None:
            assert rows[f.name].startswith("none"), f"[{table}] {f.name}: docs say {rows[f.name]!r}, code None"
        elif isinstance(code, bool) or isinstance(code, str):
            assert doc == code, f"[{table}] {f.name}: docs say {rows[f.name]!r}, code {code!r}"
        elif isinstance(code, (int, float)):
            assert doc is not None and abs(doc - code) <= 1e-12 * max(1.0, abs(code)), \
                f"[{table}] {f.name}: docs say {rows[f.name]!r}, code {code!r}"
        elif isinstance(code, tuple) and all(isinstance(x, (int, float)) for x in code):
            assert doc == tuple(float(x) for x in code), \
                f"[{table}] {f.name}: docs say {rows[f.name]!r}, code {code!r}"


def test_the_check_catches_a_wrong_default():
    """The parser reads what a row says (so a stale default would fail the test above)."""
    rows = _rows("| field | default | reason |\n|---|---|---|\n| `alpha` | 0.2 g s⁻² | x |\n",
                 "swimmer.body")
    assert _first_value(rows["alpha"]) == 0.2 != P.BodyParams().alpha
    assert _first_value("(−4, 0, −8) µm") == (-4.0, 0.0, -8.0)
    assert _first_value("**1.0e-3** g µm³ s⁻²") == 1e-3
