# SPDX-License-Identifier: GPL-3.0-or-later
"""One log type for everything the add-on tells a user: the material panel's rows, operator reports,
the command line's output, the viewport's errors and the bake's warnings.

A :class:`Log` collects :class:`Entry` records (severity, message, and where: "object / material",
"viewport", ...); each place that shows them replays the log its own way (``self.report`` in an
operator, ``print`` on the command line, a row per entry in the panel, results.json's warnings list),
as glTF-Blender-IO's io/com/debug.py logs once and prints or reports per caller.  Pure Python.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace

ERROR = "ERROR"  # not drawn / not done
WARNING = "WARNING"  # done, but differs from Blender or from what was asked
INFO = "INFO"  # for the artist
SEVERITIES = (ERROR, WARNING, INFO)


@dataclass(frozen=True)
class Entry:
    severity: str  # ERROR, WARNING or INFO
    message: str
    where: str = ""  # what it is about ("object / material", "viewport"); "" when the place says it

    @property
    def text(self) -> str:
        """The message as shown where the place is not implied: "where: message"."""
        return f"{self.where}: {self.message}" if self.where else self.message

    def at(self, where: str) -> Entry:
        return replace(self, where=where)


class Log:
    """Entries in the order they were added."""

    def __init__(self, entries: Iterable[Entry] = ()) -> None:
        self.entries: list[Entry] = list(entries)

    def add(self, severity: str, message: str, where: str = "", *, once: bool = False) -> Entry:
        """Add an entry; with ``once``, an equal entry already in the log is not added again."""
        entry = Entry(severity, message, where)
        if not (once and entry in self.entries):
            self.entries.append(entry)
        return entry

    def error(self, message: str, where: str = "") -> Entry:
        return self.add(ERROR, message, where)

    def warning(self, message: str, where: str = "") -> Entry:
        return self.add(WARNING, message, where)

    def info(self, message: str, where: str = "") -> Entry:
        return self.add(INFO, message, where)

    def extend(self, entries: Iterable[Entry], where: str | None = None) -> None:
        """Add entries (``where`` given: placed there, as scene reading's per-material problems)."""
        self.entries.extend(e if where is None else e.at(where) for e in entries)

    def set_at(self, where: str, severity: str, message: str) -> bool:
        """The one entry at ``where``, replacing earlier ones; True when it changed (new or different)."""
        if [(e.severity, e.message) for e in self.at(where)] == [(severity, message)]:
            return False
        self.drop(where)
        self.add(severity, message, where)
        return True

    def at(self, where: str) -> list[Entry]:
        return [e for e in self.entries if e.where == where]

    def drop(self, where: str) -> None:
        self.entries = [e for e in self.entries if e.where != where]

    def wheres(self) -> set[str]:
        return {e.where for e in self.entries}

    def of(self, *severities: str) -> list[Entry]:
        return [e for e in self.entries if e.severity in severities]

    def texts(self, *severities: str) -> list[str]:
        """Each entry's text (of these severities; all without)."""
        return [e.text for e in self.entries if not severities or e.severity in severities]

    @property
    def has_errors(self) -> bool:
        return any(e.severity == ERROR for e in self.entries)

    def replay(self, show: Callable[[Entry], object]) -> None:
        """Show every entry, in order, the caller's way (report, print, a panel row)."""
        for entry in self.entries:
            show(entry)

    def __iter__(self) -> Iterator[Entry]:
        return iter(list(self.entries))

    def __len__(self) -> int:
        return len(self.entries)

    def __repr__(self) -> str:
        return f"Log({self.entries!r})"
