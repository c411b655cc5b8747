"""The documentation: citations that resolve, a short README, every page in the nav.

* every citation of a page under ``docs/`` (``docs/<page>.md``, optionally followed by
  ``§N``) in the library, the tests, the benchmarks and the README names a page that
  exists and, with ``§N``, a heading numbered N in it (``## 13. Obstacle step``,
  ``### 3.1 Recommended vector form``);
* the library no longer reads or cites the specs beside the checkout (the sibling
  folder the specs came from: :data:`BESIDE`);
* the README stays at most 200 lines, and its relative links resolve;
* every Markdown page under ``docs/`` is in ``mkdocs.yml``'s nav, and every nav entry
  is a page (``mkdocs build --strict`` itself runs in ``make test``, target ``docs``).
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest
import yaml
from helpers.paths import ROOT

DOCS = ROOT / "docs"
README = ROOT / "README.md"
LIBRARY = ("companion", "guidance", "estimation", "obstacles", "sitl_harness")
README_MAX_LINES = 200

# docs/<page>.md, then optionally "§N" or "§N.M" (a space between them or not)
CITATION = re.compile(r"\bdocs/((?:[\w-]+/)*[\w-]+\.md)(?:\s?§\s?(\d+(?:\.\d+)*))?")
MD_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _cited_in() -> list[Path]:
    files = [p for pkg in LIBRARY for p in (ROOT / pkg).rglob("*.py")]
    files += (ROOT / "tests").rglob("*.py")
    files += [p for p in (ROOT / "benchmarks").rglob("*") if p.suffix in (".py", ".md")]
    files.append(README)
    return sorted(p for p in files if p.is_file() and "__pycache__" not in p.parts)


@cache
def _citations() -> list[tuple[str, str, str | None]]:
    """(where, page, section) for every citation of a docs page."""
    out = []
    for path in _cited_in():
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in CITATION.finditer(line):
                out.append((f"{path.relative_to(ROOT)}:{lineno}", m[1], m[2]))
    return out


def _section_numbers(page: Path) -> set[str]:
    """The numbers of a page's numbered headings: "13" for "## 13. ...", "3.1" for "### 3.1 ..."."""
    nums = set()
    for line in page.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#{1,6}\s+(\d+(?:\.\d+)*)\.?\s", line)
        if m:
            nums.add(m[1])
    return nums


def test_the_code_cites_docs_pages():
    cited = {page for _, page, _ in _citations()}
    assert "spec/guidance-math.md" in cited  # the pattern finds what the code cites
    assert any(sec for _, page, sec in _citations() if page == "spec/guidance-math.md")


def test_every_cited_page_and_section_exists():
    missing = []
    for where, page, section in _citations():
        path = DOCS / page
        if not path.is_file():
            missing.append(f"{where}: docs/{page} does not exist")
        elif section is not None and section not in _section_numbers(path):
            missing.append(f"{where}: docs/{page} has no heading numbered {section}")
    assert not missing, "\n".join(missing)


def test_section_numbers_are_read_from_headings(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Title\n\n## 1. One\n\n### 3.1 Sub\n\n## 13. Thirteen\n\nsee §7\n")
    assert _section_numbers(page) == {"1", "3.1", "13"}
    # the made-up pages split so that this file does not cite them itself
    found = CITATION.findall("docs/spec/guidance-math.md §13 and " "docs" "/a/b.md§3.1, "
                             "docs" "/c.md")
    assert found == [("spec/guidance-math.md", "13"), ("a/b.md", "3.1"), ("c.md", "")]


# the two spellings of the sibling folder the specs came from, built from parts so that
# this guard does not itself name a path outside the repository
BESIDE = ("/".join(("shared", "spec")), "/".join(("..", "shared")))


@pytest.mark.parametrize("needle", BESIDE)
def test_the_library_does_not_reach_beside_the_checkout(needle):
    hits = [f"{p.relative_to(ROOT)}:{n}"
            for pkg in LIBRARY for p in sorted((ROOT / pkg).rglob("*"))
            if p.is_file() and p.suffix in (".py", ".json", ".md")
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if needle in line]
    assert not hits, f"{needle} referenced in the library:\n" + "\n".join(hits)


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES})"


def test_readme_links_resolve():
    broken = []
    for target in MD_LINK.findall(README.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor of the README itself
        if not (ROOT / target.split("#")[0]).exists():
            broken.append(target)
    assert not broken, f"README.md links to missing files: {broken}"


def _nav_pages(nav: object) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, list):
        return [p for item in nav for p in _nav_pages(item)]
    if isinstance(nav, dict):
        return [p for value in nav.values() for p in _nav_pages(value)]
    return []


def test_every_page_is_in_the_nav_and_every_nav_entry_is_a_page():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    assert config.get("strict") is True
    nav = [p for p in _nav_pages(config["nav"]) if not re.match(r"[a-z]+://", p)]
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md"))
    assert sorted(set(pages) - set(nav)) == [], "pages under docs/ missing from the nav"
    assert sorted(set(nav) - set(pages)) == [], "nav entries without a page"
    assert len(nav) == len(set(nav)), "a page is in the nav twice"
