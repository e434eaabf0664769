"""Settings tables: the one check that a TOML table (or a session's JSON object) names only
fields of its frozen dataclass."""
from __future__ import annotations

from dataclasses import fields
from typing import Iterable, Mapping


def field_names(cls) -> set[str]:
    """The field names of a dataclass (class or instance)."""
    return {f.name for f in fields(cls)}


def check_keys(table: Mapping, known: Iterable[str], what: str, hint: str = "", error: type = ValueError) -> None:
    """Raise ``error`` naming the keys of ``table`` that are not in ``known``.

    what: what the keys are, as the user knows them ("[fitness] keys", "tables");
    hint: appended after the unknown keys (e.g. where they belong instead).
    """
    known = set(known)
    unknown = sorted(set(table) - known)
    if unknown:
        raise error(f"unknown {what} {unknown}{hint}; known: {sorted(known)}")
