# SPDX-License-Identifier: GPL-3.0-or-later
"""The README's generated sections: text between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``.

Every benchmark that writes a README table (``bench``, ``stages``, ``accuracy``, ``curved_cost``,
``viewport``, ``map_size_cost``) replaces its own section through here and nothing else of the file.
Pure.
"""

from __future__ import annotations

from pathlib import Path


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def replace_section(text: str, name: str, body: str) -> str:
    """`text` with section `name`'s content replaced by `body` (one newline after the begin marker and
    before the end marker); the markers must be there once, in order."""
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"expected one {begin} ... {end} pair in the README")
    head, rest = text.split(begin)
    _old, tail = rest.split(end)
    return f"{head}{begin}\n{body.rstrip(chr(10))}\n{end}{tail}"


def write_section(readme: Path, name: str, body: str) -> None:
    readme.write_text(replace_section(readme.read_text(encoding="utf-8"), name, body), encoding="utf-8")
