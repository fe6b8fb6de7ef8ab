"""The import rule of the layout: a service imports ``common/``, ``bodies/`` and its own package, never the
``sbd`` tool nor another service; ``common/`` imports nothing of ours but ``common/``. Imports inside functions
count too. The test lists every violation at once.

The repository stands on its own: code, configs and tests cite no design file outside it, and every
``docs/<doc>.md §N`` anywhere names a section that docs/<doc>.md has."""
from __future__ import annotations

import ast
import re
from functools import cache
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


# --- the repository stands on its own: citations name files and sections that are here ----------------------

CITING = ("common", "services", "sbd", "bodies", "tests", "compose.yaml")  # code, configs and tests
TEXT_SUFFIXES = {".py", ".toml", ".yaml", ".md", ".js", ".html", ".ino", ".txt"}
# being rewritten elsewhere with its citations mapped; drop this entry once that rewrite is merged
PENDING: tuple[str, ...] = ()
# a design file by its bare name (docs/<doc>.md is ours; README.md names a README beside it), the folder beside the
# repository, the extensions file folded into docs/WIRE.md, an issue, the brief
OUTSIDE = re.compile(r"(?<![\w/.-])(?!README\.md)[A-Z][A-Z_-]*\.md|\.\./shared|shared/design|WIRE-EXTENSIONS"
                     r"|\bthe brief\b|\b[Ii]ssues? #?\d+")
CITATION = re.compile(r"docs/(\w+)\.md((?:[\s,;()–-]*§\d+(?:\.\d+)*)*)")  # docs/<doc>.md §N, §M–§K ...
SECTION = re.compile(r"§(\d+(?:\.\d+)*)")
HEADING = re.compile(r"^#+ (\d+(?:\.\d+)*)\.?\s", re.M)  # "## 2. Payloads", "### 2.1 Encoding"


def text_files(*tops: str) -> list[Path]:
    """The text files under each of ``tops`` (a folder or a file), in path order; caches left out."""
    out: list[Path] = []
    for top in tops:
        path = ROOT / top
        files = [path] if path.is_file() else sorted(path.rglob("*"))
        out += [f for f in files if f.suffix in TEXT_SUFFIXES and f.is_file() and "__pycache__" not in f.parts]
    return out


@cache
def sections(doc: str) -> set[str] | None:
    """The section numbers of docs/<doc>.md (``{"1", "1.1", ...}``), or None when there is no such file."""
    path = ROOT / "docs" / f"{doc}.md"
    return set(HEADING.findall(path.read_text(encoding="utf-8"))) if path.is_file() else None


def bad_citations(text: str, rel: Path) -> list[str]:
    """Every citation in ``text`` (of the file ``rel``) of a docs file or section that does not exist, as
    ``file:line: citation``. In docs/<doc>.md a bare §N is its own section."""
    own = rel.stem if rel.parent == Path("docs") else None
    cited: list[tuple[int, str, str]] = []  # (offset, doc, section or "")
    covered = []
    for m in CITATION.finditer(text):
        covered.append(m.span())
        cited += [(m.start(), m.group(1), "")] + [(m.start(), m.group(1), s) for s in SECTION.findall(m.group(2))]
    if own:
        cited += [(m.start(), own, m.group(1)) for m in SECTION.finditer(text)
                  if not any(a <= m.start() < b for a, b in covered)]
    found = []
    for offset, doc, section in cited:
        have = sections(doc)
        if have is None or (section and section not in have):
            line = text.count("\n", 0, offset) + 1
            found.append(f"{rel}:{line}: docs/{doc}.md" + (f" §{section}" if section else ""))
    return found


def test_code_cites_no_design_file_outside_the_repository() -> None:
    found = []
    for path in text_files(*CITING):
        rel = path.relative_to(ROOT).as_posix()
        if path == Path(__file__).resolve() or rel.startswith(PENDING):
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            found += [f"{rel}:{number}: {m.group()}" for m in OUTSIDE.finditer(line)]
    assert found == []


def test_every_docs_citation_names_a_section_that_exists() -> None:
    found = []
    for path in text_files(*CITING, "README.md", "docs"):
        if path != Path(__file__).resolve():  # this file spells out citations that must fail
            found += bad_citations(path.read_text(encoding="utf-8", errors="replace"), path.relative_to(ROOT))
    assert found == []


def test_bad_citations_finds_missing_sections_and_docs() -> None:
    # the checker on this repository's docs: real sections pass; an absent section, the far end of a range and
    # an absent doc fail; in a doc a bare § is its own section
    code = "docs/WIRE.md §4.2, §9.9; docs/WIRE.md §2–§99 (docs/ZENOH.md §6); docs/NOWHERE.md §1\n"
    assert bad_citations(code, Path("common/x.py")) == [
        "common/x.py:1: docs/WIRE.md §9.9", "common/x.py:1: docs/WIRE.md §99",
        "common/x.py:1: docs/NOWHERE.md", "common/x.py:1: docs/NOWHERE.md §1"]
    assert bad_citations("as §1.1 says;\nbut §8.1 does not\n", Path("docs/ALGORITHMS.md")) == [
        "docs/ALGORITHMS.md:2: docs/ALGORITHMS.md §8.1"]


def test_outside_pattern() -> None:
    hits = [m.group() for m in OUTSIDE.finditer(
        "(WIRE.md, Commands) `DEVICES.md` ../shared/seeds/ shared/design/ZENOH.md WIRE-EXTENSIONS the brief's "
        "(issue 10)")]
    assert hits == ["WIRE.md", "DEVICES.md", "../shared", "shared/design", "WIRE-EXTENSIONS", "the brief",
                    "issue 10"]
    assert OUTSIDE.search("docs/WIRE.md §4.2, services/dashboard/README.md (README.md), a brief pause") is None


CONFLICT = re.compile(r"^(<{7}|>{7})( |$)|^={7}$", re.M)  # a merge's markers, left in a file


def test_no_file_keeps_a_merge_conflict_marker() -> None:
    found = [f"{p.relative_to(ROOT).as_posix()}:{text[:m.start()].count(chr(10)) + 1}"
             for p in text_files("common", "services", "sbd", "bodies", "tests", "docs", "README.md", "compose.yaml",
                                 "pyproject.toml")
             for text in [p.read_text(encoding="utf-8", errors="replace")] for m in CONFLICT.finditer(text)]
    assert found == []
    assert CONFLICT.search("a\n<<<<<<< HEAD\nb\n=======\nc\n>>>>>>> topic\n")  # the pattern finds real ones
    assert not CONFLICT.search("# ====== a rule\n<<<<<<<< not one\n")
