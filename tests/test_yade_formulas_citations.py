"""Every "§N" the code and the docs cite resolves to a section of docs/yade-formulas.md.

The citations read "yade-formulas §N.M", or a bare "§N" in a text that already named the page;
lists such as "§2.2, §3.2" cite each number. A citation resolves when the page has a heading numbered N.M ("## 7. ..." or "### 7.1 ...").
A "§N" right after another page's name ("docs/periodic.md §12", "[periodic.md](periodic.md) §12")
cites that page, and the bare "§N" of a page numbered on its own (:data:`SELF_NUMBERED`) cite its
own headings: each resolves there.
"""
from __future__ import annotations

import re
from pathlib import Path

TOP = Path(__file__).resolve().parent.parent
FORMULAS = TOP / "docs" / "yade-formulas.md"
#: folders that are not the project's text (environments, caches, build and run outputs)
SKIPPED = {".git", ".venv", "build", "out", "__pycache__", ".pytest_cache", ".hypothesis"}
CITATION = re.compile(r"§\s?(\d+(?:\.\d+)*)")
HEADING = re.compile(r"^#{2,4} (\d+(?:\.\d+)*)\.?\s", re.MULTILINE)
#: the name of another page just before a citation: "docs/NAME.md §N", "[NAME.md](NAME.md) §N"
PAGE_BEFORE = re.compile(r"([\w-]+)(\.md\)?)?\s*$")
#: pages whose bare citations are to their own numbered sections
SELF_NUMBERED = {Path("docs", "periodic.md")}


def section_numbers(text: str) -> set[str]:
    """The numbers of the numbered headings of a Markdown page."""
    return set(HEADING.findall(text))


def citations(top: Path) -> dict[str, list[str]]:
    """{"N.M": ["path:line", ...]} over the .py and .md files under ``top``; a citation of another
    page is keyed "NAME.md N.M" (docs/NAME.md)."""
    found: dict[str, list[str]] = {}
    for path in sorted(top.rglob("*")):
        rel = path.relative_to(top)
        if path.suffix not in (".py", ".md") or SKIPPED & set(rel.parts) or rel.parts[0].endswith(".egg-info"):
            continue
        if rel.parts[:2] == ("reports", "latest"):
            continue
        own = f"{rel.name} " if rel in SELF_NUMBERED else ""
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            for match in CITATION.finditer(line):
                before = PAGE_BEFORE.search(line[:match.start()])
                name = before.group(1) if before and (before.group(2) or before.group(1) == "yade-formulas") else None
                page = "" if name == "yade-formulas" else f"{name}.md " if name else own
                found.setdefault(page + match.group(1), []).append(f"{rel}:{number}")
    return found


def unresolved(top: Path, page: Path) -> dict[str, list[str]]:
    """The citations of ``page`` (and of the other pages named) without a heading of that number."""
    headings = {"": section_numbers(page.read_text(encoding="utf-8"))}
    missing = {}
    for key, where in citations(top).items():
        name, _, section = key.rpartition(" ")
        if name not in headings:
            other = top / "docs" / name
            headings[name] = section_numbers(other.read_text(encoding="utf-8")) if other.is_file() else set()
        if section not in headings[name]:
            missing[key] = where
    return missing


def test_every_cited_section_has_a_heading():
    assert len(citations(TOP)) >= 15          # the code cites most of the page
    assert unresolved(TOP, FORMULAS) == {}


def test_the_sections_are_numbered_as_the_citations_expect():
    """0 to 11 and the subsections the code cites, each heading once."""
    numbers = HEADING.findall(FORMULAS.read_text(encoding="utf-8"))
    assert len(numbers) == len(set(numbers))
    assert {str(k) for k in range(12)} <= set(numbers)
    assert {"1.1", "1.3", "1.5", "1.6", "2.1", "2.2", "3.1", "3.2", "7.1", "7.4", "7.5", "7.6"} <= set(numbers)


def test_a_citation_without_a_heading_is_reported(tmp_path):
    sign = "\u00a7"                            # spelled out, so that this file cites nothing itself
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "yade-formulas.md"
    page.write_text("# YADE\n\n## 2. Materials\n\n### 2.1 FrictMat\n\n## 3. Laws\n")
    (tmp_path / "law.py").write_text(f"# kn as in yade-formulas {sign}2.1, the radial return of yade-formulas {sign}3.1\n"
                                     f"x = 1  # the shear force of {sign}2.2, {sign}3\n")
    (tmp_path / "notes.md").write_text(f"See {sign}12.\n")
    (tmp_path / "docs" / "cell.md").write_text("# Cell\n\n## 4. Shift\n")
    (tmp_path / "run.py").write_text(f"# docs/cell.md {sign}4 and [cell.md](cell.md) {sign}5; yade-formulas {sign}3\n")
    (tmp_path / "docs" / "periodic.md").write_text(f"## 1. Own\n\nSee {sign}1 and {sign}2, and yade-formulas {sign}2.1.\n")
    (tmp_path / ".venv").mkdir()
    (tmp_path / ".venv" / "other.py").write_text(f"# {sign}99\n")
    assert unresolved(tmp_path, page) == {"2.2": ["law.py:2"], "3.1": ["law.py:1"], "12": ["notes.md:1"],
                                          "cell.md 5": ["run.py:1"], "periodic.md 2": ["docs/periodic.md:3"]}
