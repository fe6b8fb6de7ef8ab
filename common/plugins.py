"""Things chosen by name, once: a ``Registry`` per kind (services, tracker sources, device drivers, kinematic
models, matcher algorithms, ...). A name maps to an object registered in code (``@REG.register("so101")`` on
a class or config dataclass, as LeRobot registers its robot configs) or to a ``"module:attr"`` path imported
only when first used; other packages add their own through an entry point group (``sbd.drivers`` ...), the
way python-can finds its interfaces. Built-in names win over entry points of the same name.
"""
from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any, Callable, Generic, Iterator, TypeVar

T = TypeVar("T")


class UnknownName(ValueError):
    """A name no registry entry has; the message lists the known names."""


class Registry(Generic[T]):
    """Names of one kind of thing. ``kind`` is how errors call it (``"--driver"``, ``"kinematic model"``);
    ``group`` is the entry point group third-party packages register under (``None``: built-ins only);
    ``entries``: built-in names, as ``add`` takes them."""

    def __init__(self, kind: str, group: str | None = None, entries: dict[str, T | str] | None = None) -> None:
        self.kind = kind
        self.group = group
        self._entries: dict[str, T | str] = {}
        for name, obj in (entries or {}).items():
            self.add(name, obj)

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: ``@REG.register("name")`` on a class (or any object) registers it under ``name``."""
        def add(obj: T) -> T:
            self.add(name, obj)
            return obj
        return add

    def add(self, name: str, obj: T | str) -> None:
        """Register ``obj``, or a ``"module:attr"`` path to import when first used."""
        if name in self._entries and self._entries[name] is not obj:
            raise ValueError(f"{self.kind} {name!r} is registered twice")
        self._entries[name] = obj

    def _all(self) -> dict[str, T | str]:
        found: dict[str, T | str] = {}
        if self.group:
            for ep in entry_points(group=self.group):
                found[ep.name] = ep.value
        found.update(self._entries)
        return found

    def remove(self, name: str) -> None:
        """Forget a name registered in code (entry points stay)."""
        self._entries.pop(name, None)

    def names(self) -> list[str]:
        return sorted(self._all())

    def __iter__(self) -> Iterator[str]:
        """The names, so that a registry serves as an option's ``choices``."""
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return name in self._all()

    def get(self, name: str) -> T:
        """The object registered under ``name`` (imported now if registered by path)."""
        entry = self._all().get(name)
        if entry is None:
            raise UnknownName(f"unknown {self.kind} {name!r}; known: {', '.join(self.names()) or '(none)'}")
        return load(entry) if isinstance(entry, str) else entry


def load(path: str) -> Any:
    """Import ``"module:attr"``."""
    module, _, attr = path.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj
