"""One registry type for everything chosen by name: laws, plants, transports.

A :class:`Registry` holds entries that have a ``name``; their capabilities are fields of
the entry (a law's ``estimator``, a plant's ``aircraft``, a transport's ``in_process``),
so nothing outside a registry compares a name. Every registry has the same
``register`` / ``replace`` / ``unregister`` / ``get`` and raises the same
:class:`ScenarioError` (re-exported as :class:`cosim.errors.ScenarioError`).
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

__all__ = ["Registry", "ScenarioError"]


class ScenarioError(ValueError):
    """A scenario or command line that cannot be run as given.

    The message names the offending key (or assumption and agents, or name) and says
    what to change.
    """


T = TypeVar("T")


class Registry(Generic[T]):
    """Entries by name, in the order they were registered. ``kind`` names them in errors
    (``unknown plant 'x'; choose one of ideal, pointmass, jsbsim``)."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T] = {}

    def register(self, entry: T, *, replace: bool = False) -> T:
        """Add ``entry`` (refused if its name is taken, unless ``replace``)."""
        name = getattr(entry, "name", None)
        if not isinstance(name, str) or not name:
            raise ScenarioError(f"a {self.kind} needs a non-empty name, got {name!r}")
        if name in self._entries and not replace:
            raise ScenarioError(f"a {self.kind} named {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def replace(self, entry: T) -> T:
        """Add ``entry``, replacing the one of its name if there is one."""
        return self.register(entry, replace=True)

    def unregister(self, name: str) -> None:
        """Remove entry ``name`` (nothing if there is none)."""
        self._entries.pop(name, None)

    def get(self, name: str) -> T:
        """The entry ``name``; a :class:`ScenarioError` listing the names if there is none."""
        try:
            return self._entries[name]
        except KeyError:
            raise ScenarioError(f"unknown {self.kind} {name!r}; choose one of "
                                f"{', '.join(self._entries)}") from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return repr(self.names())
