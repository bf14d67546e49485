"""The claims index, ``docs/claims.md``, names real tests and leaves no part of the docs out.

- Every row is ``| claim | where | tests |``; the tests are ``tests/FILE.py::NAME`` or
  ``tests/FILE.py::CLASS::NAME`` separated by ``<br>``, and each one is defined there (read
  with ``ast``, so a test that was renamed or deleted fails this one).
- ``where`` is ``README § HEADING`` (a ``#`` or ``##`` heading of the README), or the path of a
  page under ``docs/``, optionally with ``§ HEADING`` (a heading of that page).
- The rule for the README: every section (the title's and each ``##``) makes claims (each
  holds a number or a promise today), so every section has at least one row. A new section
  gets its row when it is written.
- Every guide page in ``docs/guides/`` has at least one row.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLAIMS = ROOT / "docs" / "claims.md"
HEADER = "| claim, as worded | where (README section or doc page) | backing test(s) |"
_TEST = re.compile(r"^(tests/[\w/]+\.py)::(\w+)(?:::(\w+))?$")


def rows(text: str) -> list[tuple[str, str, list[str]]]:
    """(claim, where, tests) of each row of the table under HEADER."""
    lines = text.splitlines()
    assert HEADER in lines, f"no table with the header {HEADER!r}"
    found = []
    for line in lines[lines.index(HEADER) + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        assert len(cells) == 3, f"not three cells: {line}"
        claim, where, tests = cells
        found.append((claim, where, [t.strip() for t in tests.split("<br>") if t.strip()]))
    return found


@cache
def _defined(path: Path) -> frozenset[str]:
    """'name' of each module-level test function and 'Class::name' of each method."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            names.update(f"{node.name}::{f.name}" for f in node.body
                         if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef))
    return frozenset(names)


def headings(path: Path, levels: tuple[str, ...] = ("#", "##", "###")) -> list[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.M | re.S)
    return [m.group(2).strip() for m in re.finditer(r"^(#+) (.+)$", text, re.M)
            if m.group(1) in levels]


def problems(table: list[tuple[str, str, list[str]]], root: Path = ROOT) -> list[str]:
    """What is wrong with the rows of a claims table (empty: nothing)."""
    found = []
    readme = headings(root / "README.md", ("#", "##"))
    for claim, where, tests in table:
        if not claim:
            found.append(f"a row with no claim: {where}")
        if not tests:
            found.append(f"'{claim}': no backing test")
        for test in tests:
            m = _TEST.match(test)
            if m is None:
                found.append(f"'{claim}': {test!r} is not tests/FILE.py::NAME")
                continue
            path, name = root / m.group(1), "::".join(filter(None, m.group(2, 3)))
            if not path.is_file() or name not in _defined(path):
                found.append(f"'{claim}': {test} is not defined")
        page, _, section = (s.strip() for s in where.partition("§"))
        if page == "README":
            if section not in readme:
                found.append(f"'{claim}': README has no section '{section}'")
        elif not page.startswith("docs/") or not (root / page).is_file():
            found.append(f"'{claim}': '{page}' is not a page under docs/")
        elif section and section not in headings(root / page):
            found.append(f"'{claim}': {page} has no section '{section}'")
    return found


def uncovered(table: list[tuple[str, str, list[str]]], root: Path = ROOT) -> list[str]:
    """README sections and guide pages without a row."""
    places = {(w.partition("§")[0].strip(), w.partition("§")[2].strip()) for _, w, _ in table}
    pages = {page for page, _ in places}
    missing = [f"README § {h}" for h in headings(root / "README.md", ("#", "##"))
               if ("README", h) not in places]
    missing += [str(p.relative_to(root)) for p in sorted((root / "docs" / "guides").glob("*.md"))
                if str(p.relative_to(root)) not in pages]
    return missing


def test_every_backing_test_exists_and_every_place_is_real() -> None:
    table = rows(CLAIMS.read_text())
    assert len(table) >= 40, "the index lost its rows"
    assert problems(table) == []


def test_every_readme_section_and_every_guide_page_has_a_claim() -> None:
    assert uncovered(rows(CLAIMS.read_text())) == []


def test_the_checks_catch_a_missing_test_a_bad_place_and_an_uncovered_page(
        tmp_path: Path) -> None:
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text(
        "def test_a():\n    pass\n\nclass TestB:\n    def test_c(self):\n        pass\n")
    (tmp_path / "docs" / "guides").mkdir(parents=True)
    (tmp_path / "docs" / "guides" / "tool.md").write_text("# Tool\n\n## Use\n")
    (tmp_path / "docs" / "guides" / "empty.md").write_text("# Empty\n")
    (tmp_path / "README.md").write_text("# x\n\n## One\n\n```sh\n## not a heading\n```\n")
    good = [("a", "README § x", ["tests/test_x.py::test_a"]),
            ("b", "README § One", ["tests/test_x.py::TestB::test_c"]),
            ("c", "docs/guides/tool.md § Use", ["tests/test_x.py::test_a"])]
    assert problems(good, tmp_path) == []
    assert uncovered(good, tmp_path) == ["docs/guides/empty.md"]
    bad = [("a", "README § not a heading", ["tests/test_x.py::test_gone"]),
           ("b", "docs/guides/tool.md § Nowhere", ["tests/test_x.py::test_c"]),
           ("c", "docs/missing.md", []), ("d", "README § One", ["test_x.py::test_a"])]
    assert len(problems(bad, tmp_path)) == 7
    assert set(uncovered(bad, tmp_path)) == {"README § x", "docs/guides/empty.md"}


def test_the_suite_has_a_per_test_timeout_and_a_fast_subset() -> None:
    """README § morphquad: a hung test fails after 300 s with its name; -m "not slow" leaves
    out the slow tests (how fast the rest runs is measured, not asserted); two workers run the
    suite, a module on one."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    options = project["tool"]["pytest"]["ini_options"]
    assert options["timeout"] == 300
    assert "--strict-markers" in options["addopts"]
    assert any(m.startswith("slow:") for m in options["markers"])
    assert any(d.startswith("pytest-timeout") for d in project["project"]
               ["optional-dependencies"]["test"])
    assert "-n 2 --dist loadscope --no-loadscope-reorder" in options["addopts"]
    assert any(d.startswith("pytest-xdist") for d in project["project"]
               ["optional-dependencies"]["test"])
