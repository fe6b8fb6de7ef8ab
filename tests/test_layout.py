"""The import rule of the layout: a service imports ``common/``, ``bodies/`` and its own package, never the
``sbd`` tool nor another service; ``common/`` imports nothing of ours but ``common/``. Imports inside functions
count too. The test lists every violation at once."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("common", "services", "sbd", "bodies")  # our top-level packages


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file at ``path``; relative imports resolved."""
    package = list(path.relative_to(ROOT).parent.parts)  # what a relative import starts from
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
    return out


def violations(top: str) -> list[str]:
    """Every import under ``top`` (``"services"`` or ``"common"``) that breaks the rule, as ``file:line: module``."""
    found = []
    for path in sorted((ROOT / top).rglob("*.py")):
        rel = path.relative_to(ROOT)
        own = ".".join(rel.parts[:2])  # services.<name>, or common.<module>
        for line, name in imported_modules(path):
            parts = name.split(".")
            if parts[0] not in OURS:
                continue  # the standard library and third-party packages
            if top == "services":
                bad = parts[0] == "sbd" or (parts[0] == "services" and len(parts) > 1
                                            and ".".join(parts[:2]) != own)
            else:
                bad = parts[0] != "common"
            if bad:
                found.append(f"{rel}:{line}: {name}")
    return found


def test_imported_modules_resolves_relative_imports() -> None:
    # the resolution the rule relies on, checked on one of this repository's files (``from .profiles import``)
    names = {n for _, n in imported_modules(ROOT / "services" / "kinematics" / "diff_drive.py")}
    assert "services.kinematics.profiles" in names and "common.geometry" in names


def test_services_import_no_other_service_and_not_the_tool() -> None:
    assert violations("services") == []


def test_common_imports_only_common() -> None:
    assert violations("common") == []
