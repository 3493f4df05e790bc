"""Case files: TOML read once, strictly checked, never executed.

A case directory holds ``case.toml``. Its ``[case] type`` names what is simulated; each type
declares its tables and keys with defaults and checks here, and an unknown key, a wrong type or
an out-of-range value raises :class:`CaseError` naming the field (the CLI turns it into exit
code 2 before any output directory exists).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["CaseError", "Field", "read_case", "read_toml", "check_table"]


class CaseError(ValueError):
    """A problem with a case file; the message names the field and the reason."""


@dataclass(frozen=True)
class Field:
    """One key of a case table: its default, accepted Python types and an optional check.

    ``check(value)`` returns None when the value is fine, else the reason it is not.
    """

    default: Any
    types: tuple[type, ...]
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


def positive(v: Any) -> str | None:
    return None if (math.isfinite(v) and v > 0) else "must be positive and finite"


def read_case(case_dir: Path) -> tuple[dict[str, Any], str]:
    """Read ``case_dir/case.toml``; return (the parsed tables, the file's text)."""
    case_dir = Path(case_dir)
    path = case_dir / "case.toml"
    if not case_dir.is_dir():
        raise CaseError(f"{case_dir}: no such case directory")
    if not path.is_file():
        raise CaseError(f"{path}: missing (a case directory holds case.toml)")
    return read_toml(path)


#: the largest case or sweep file read [bytes]
MAX_FILE_BYTES = 1 << 20


def read_toml(path: Path) -> tuple[dict[str, Any], str]:
    """Parse a case or sweep file; CaseError (naming the file) for anything that is not a
    UTF-8 TOML document without byte-order mark, of at most MAX_FILE_BYTES, nested sanely."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CaseError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise CaseError(f"{path}: {len(raw)} bytes, more than a case file needs "
                        f"(at most {MAX_FILE_BYTES})")
    if raw.startswith(b"\xef\xbb\xbf"):
        raise CaseError(f"{path}: starts with a UTF-8 byte-order mark; save it as UTF-8 without "
                        "BOM")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise CaseError(f"{path}: not UTF-8 text (byte {exc.start}, line {line}); save it as "
                        "UTF-8") from None
    if "\x00" in text:
        raise CaseError(f"{path}: contains a NUL character; not a text file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise CaseError(f"{path}: not valid TOML: nested too deeply") from None
    _check_depth(path, data, 0)
    return data, text


def _check_depth(path: Path, v: Any, depth: int) -> None:
    if depth > 16:
        raise CaseError(f"{path}: tables or arrays nested more than 16 deep")
    if isinstance(v, dict):
        for x in v.values():
            _check_depth(path, x, depth + 1)
    elif isinstance(v, list):
        for x in v:
            _check_depth(path, x, depth + 1)


def check_table(where: str, table: Any, fields: Mapping[str, Field]) -> dict[str, Any]:
    """Validate one table against its fields; return it with defaults filled in.

    Raises CaseError for a non-table, an unknown key (suggesting the nearest valid one), a value
    of the wrong type or one that fails its check.
    """
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise CaseError(f"[{where}]: expected a table, got {type(table).__name__}")
    for key in table:
        if key not in fields:
            near = difflib.get_close_matches(key, list(fields), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise CaseError(f"[{where}] {key}: unknown key{hint}; valid keys: {', '.join(fields)}")
    out = {}
    for key, f in fields.items():
        v = table.get(key, f.default)
        # TOML has no int/float distinction a user cares about: accept ints for floats.
        if float in f.types and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if isinstance(v, bool) and bool not in f.types:
            raise CaseError(f"[{where}] {key}: expected {'/'.join(t.__name__ for t in f.types)}, got a boolean")
        if not isinstance(v, f.types):
            raise CaseError(f"[{where}] {key}: expected {'/'.join(t.__name__ for t in f.types)}, "
                            f"got {type(v).__name__} {v!r}")
        if f.check is not None:
            why = f.check(v)
            if why:
                raise CaseError(f"[{where}] {key} = {v!r}: {why}")
        out[key] = v
    return out
