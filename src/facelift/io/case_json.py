"""The case file as a JSON document: read strictly and checked against the v1 schema (``docs/formats.md``).

The part of :func:`facelift.io.case.load_case` that needs neither the body nor the photographs, kept apart
from it so that ``facelift run`` can refuse a missing, malformed or schema-violating case file before it
imports numpy, scipy and numba (issue 12: 0.5-0.9 s a refused command paid for nothing).  Every message is
load_case's own: it calls :func:`case_document` itself.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

from facelift.errors import CaseError

__all__ = ["case_document", "read_json_strict", "check_case_json", "case_schema", "check_length", "MAX_JSON_DEPTH",
           "MAX_INT_DIGITS"]

MAX_JSON_DEPTH = 16           # a case is 5 levels deep
MAX_INT_DIGITS = 15           # integers beyond this are not pixel sizes


def case_document(path) -> tuple[Path, str, dict]:
    """``(resolved path, label, document)`` of the case file ``path`` (or of ``case.json`` in the folder
    ``path``): read by :func:`read_json_strict` and checked by :func:`check_case_json`.

    Raises
    ------
    CaseError
        The file is missing, unreadable, not JSON or not a v1 case (the message names the field).
    """
    path = Path(path)
    label = path.name
    check_length(path, f"case '{str(path)[:60]}...'")
    if path.is_dir():
        cand = path / "case.json"
        if not cand.is_file():
            raise CaseError(f"{path}: a folder without case.json")
        path, label = cand, str(cand)
    if not path.is_file():
        raise CaseError(f"{path}: no such case file")
    path = path.resolve()  # paths inside the case (body, photos) become absolute: no cwd surprises
    text = _read_text(path, label)
    doc = _parse(text, label)
    if text != _VALID[0]:  # (the schema's verdict on a text is the same each time: ``facelift run`` asks twice)
        check_case_json(doc, label=label)
        _VALID[0] = text
    return path, label, doc


#: the last case text :func:`check_case_json` passed (one entry)
_VALID = [None]


def check_length(path, label: str) -> None:
    """:func:`facelift.io.atomic.check_path` (a path the file system can hold) as a :class:`CaseError`."""
    from facelift.errors import OutputError
    from facelift.io.atomic import check_path

    try:
        check_path(path, label)
    except OutputError as e:
        raise CaseError(str(e)) from None


class _BadNumber(str):
    """A JSON number facelift does not take (NaN, Infinity, 1e999, a 5000-digit integer); reported with its field.

    The string is the whole complaint, e.g. ``"NaN is not a finite number"``.
    """


class _Object(dict):
    """A JSON object that remembers the keys it saw twice (the last would silently win)."""

    duplicates: tuple = ()


def _pairs(pairs):
    d = _Object()
    dup = []
    for k, v in pairs:
        if k in d:
            dup.append(k)
        d[k] = v
    d.duplicates = tuple(dup)
    return d


def _parse_int(s: str):
    n = len(s.lstrip("-"))
    return int(s) if n <= MAX_INT_DIGITS else _BadNumber(f"an integer of {n} digits is too long (at most {MAX_INT_DIGITS})")


def _parse_float(s: str):
    f = float(s)
    return f if math.isfinite(f) else _BadNumber(f"{s[:30]} is beyond the range of a float")


def _scan(doc, label: str) -> None:
    """Depth, duplicate keys and non-finite numbers, with the field named (iterative: no recursion limit)."""
    stack = [(doc, [], 0)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise CaseError(f"{label}: {_field(where)}: nested more than {MAX_JSON_DEPTH} levels deep")
        if isinstance(node, _BadNumber):
            raise CaseError(f"{label}: {_field(where)}: {node}")
        if isinstance(node, dict):
            for k in getattr(node, "duplicates", ()):
                raise CaseError(f"{label}: {_field(where + [k])}: the key appears twice (the first would be ignored)")
            stack.extend((v, where + [k], depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, where + [i], depth + 1) for i, v in enumerate(node))


def read_json_strict(path, *, label: str | None = None) -> dict:
    """Parse a JSON file, refusing what ``json.loads`` lets through silently.

    Refused with a :class:`CaseError` naming the line or field: invalid JSON,
    not UTF-8, a key given twice in one object, NaN / Infinity / overflowing
    numbers, integers of more than :data:`MAX_INT_DIGITS` digits, nesting
    deeper than :data:`MAX_JSON_DEPTH`.
    """
    path = Path(path)
    label = label or path.name
    return _parse(_read_text(path, label), label)


def _read_text(path: Path, label: str) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")  # (a byte-order mark, as Windows tools write one: skipped)
    except UnicodeDecodeError:
        raise CaseError(f"{label}: not a text (UTF-8) file") from None
    except PermissionError:
        raise CaseError(f"{label}: cannot be read (permission denied)") from None
    except IsADirectoryError:
        raise CaseError(f"{label}: is a folder, not a file") from None


def _parse(text: str, label: str):
    try:
        doc = json.loads(text, object_pairs_hook=_pairs, parse_int=_parse_int, parse_float=_parse_float,
                         parse_constant=lambda c: _BadNumber(f"{c} is not a finite number"))
    except json.JSONDecodeError as e:
        raise CaseError(f"{label}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None
    except RecursionError:
        raise CaseError(f"{label}: invalid JSON: nested more than {MAX_JSON_DEPTH} levels deep") from None
    except ValueError as e:  # e.g. a number the parser itself refuses
        raise CaseError(f"{label}: invalid JSON: {str(e).splitlines()[0][:120]}") from None
    _scan(doc, label)
    return doc


def case_schema() -> dict:
    return json.loads(resources.files("facelift").joinpath("schemas/case.schema.json").read_text())


def _field(path_parts) -> str:
    out = ""
    for p in path_parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def check_case_json(doc, *, label: str = "case") -> None:
    """Validate the JSON document against the v1 schema; raise CaseError naming the field."""
    if not isinstance(doc, dict):
        raise CaseError(f"{label}: the top level must be a JSON object")
    if "facelift_case" not in doc:
        raise CaseError(f"{label}: missing field 'facelift_case' (is this a facelift case file?)")
    if doc.get("facelift_case") != 1:
        raise CaseError(f"{label}: facelift_case: unsupported format version {doc.get('facelift_case')!r} (this facelift reads 1)")
    import jsonschema

    validator = jsonschema.Draft202012Validator(case_schema())
    errors = sorted(validator.iter_errors(doc), key=lambda e: (len(e.path), list(map(str, e.path))))
    if errors:
        e = errors[0]
        where = _field(list(e.path))
        if e.validator == "required":
            missing = e.message.split("'")[1] if "'" in e.message else e.message
            raise CaseError(f"{label}: {where}: missing field '{missing}'")
        if e.validator == "additionalProperties":
            raise CaseError(f"{label}: {where}: {e.message}")
        if e.validator == "enum":
            raise CaseError(f"{label}: {where}: {e.instance!r} is not one of {e.validator_value}")
        raise CaseError(f"{label}: {where}: {e.message}")
