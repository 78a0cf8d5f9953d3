"""Read OpenFOAM dictionary files (``constant/dynamicMeshDict``, ``0/include/...``).

Only what flutterscope needs from a case: nested dictionaries, ``key value;`` entries whose
value is a number, a word, or a parenthesised list of them (vectors, tensors), and ``$name``
references to an entry read earlier in the same or an enclosing dictionary (the tutorial
writes ``referenceOrientation $orientation;``). ``#include`` and other directives are skipped;
comments (``//`` and ``/* */``) are removed. Values come back as ``float``, ``str``,
``list`` or ``dict``.
"""

from __future__ import annotations

import re
from pathlib import Path

from flutterscope.validation import InputRejected

_TOKEN = re.compile(r'"[^"]*"|[{}();]|[^\s{}();"]+')
_COMMENTS = re.compile(r"//[^\n]*|/\*.*?\*/", re.DOTALL)

FoamValue = float | str | list | dict


class FoamDictError(InputRejected):
    """A dictionary file that does not parse, or lacks an entry flutterscope needs."""


def parse_foam_dict(text: str) -> dict[str, FoamValue]:
    """Parse the text of an OpenFOAM dictionary into nested Python values.

    Parameters
    ----------
    text : str
        File contents, including the ``FoamFile`` header (kept as an ordinary sub-dictionary).

    Returns
    -------
    dict
        Entry name -> value; a repeated key keeps its last value, as OpenFOAM does.
    """
    tokens = _TOKEN.findall(_COMMENTS.sub(" ", text))
    position, entries = _parse_entries(tokens, 0, scopes=[])
    if position != len(tokens):
        raise FoamDictError(f"unbalanced '}}' at token {position} of {len(tokens)}")
    return entries


def read_foam_dict(path: str | Path) -> dict[str, FoamValue]:
    """Parse the OpenFOAM dictionary file at ``path`` (see :func:`parse_foam_dict`)."""
    path = Path(path)
    try:
        return parse_foam_dict(path.read_text())
    except FoamDictError as error:
        raise FoamDictError(f"{path}: {error}") from None


def lookup(entries: dict[str, FoamValue], dotted_name: str, *, source: str = "") -> FoamValue:
    """Value of ``a.b.c`` in nested ``entries``; :class:`FoamDictError` naming it if absent."""
    value: FoamValue = entries
    for part in dotted_name.split("."):
        if not isinstance(value, dict) or part not in value:
            where = f" in {source}" if source else ""
            raise FoamDictError(f"expected an entry '{dotted_name}'{where}; it is missing")
        value = value[part]
    return value


def _parse_entries(tokens: list[str], position: int, scopes: list[dict]) -> tuple[int, dict]:
    entries: dict[str, FoamValue] = {}
    scopes = [*scopes, entries]
    while position < len(tokens) and tokens[position] != "}":
        key = tokens[position]
        if key.startswith("#"):
            # Directives (#include, #inputMode, ...) take one argument; flutterscope reads
            # included files itself where it needs them.
            position += 2
            continue
        if key == ";":
            position += 1
            continue
        position += 1
        if position < len(tokens) and tokens[position] == "{":
            position, entries[key] = _parse_entries(tokens, position + 1, scopes)
            position += 1  # the closing '}'
            continue
        values = []
        while position < len(tokens) and tokens[position] != ";":
            position, value = _parse_value(tokens, position, scopes)
            values.append(value)
        if position >= len(tokens):
            raise FoamDictError(f"entry '{key}' is not terminated by ';'")
        position += 1
        entries[key] = values[0] if len(values) == 1 else values
    return position, entries


def _parse_value(tokens: list[str], position: int, scopes: list[dict]) -> tuple[int, FoamValue]:
    token = tokens[position]
    if token == "(":
        items = []
        position += 1
        while position < len(tokens) and tokens[position] != ")":
            position, item = _parse_value(tokens, position, scopes)
            items.append(item)
        if position >= len(tokens):
            raise FoamDictError("a list '(' is not closed by ')'")
        return position + 1, items
    if token.startswith("$"):
        return position + 1, _resolve(token[1:], scopes)
    try:
        return position + 1, float(token)
    except ValueError:
        return position + 1, token.strip('"')


def _resolve(name: str, scopes: list[dict]) -> FoamValue:
    for scope in reversed(scopes):
        if name in scope:
            return scope[name]
    raise FoamDictError(f"reference ${name} names no entry defined before it")
