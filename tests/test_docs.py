"""The documentation holds to the code: its examples run as written and its links resolve.

The README is the front door (at most 250 lines, linking every page of ``docs/``); the
rest lives in ``docs/``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
README_MAX_LINES = 250

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
"""An inline Markdown link or image: ``[text](target)``, ``![alt](target "title")``."""
REFERENCE = re.compile(r"^\s*\[[^\]]+\]:\s*(\S+)", re.M)
"""A reference-style link definition: ``[name]: target``."""
CODE = re.compile(r"^```.*?^```|`[^`\n]*`", re.S | re.M)
"""Fenced code blocks and inline code, where brackets are code, not links."""


def doc_code(page: Path, section: str, language: str = "python", index: int = 0) -> str:
    """A code block of a documentation page's section.

    Args:
        page: The Markdown file.
        section: The section's heading, without the ``##``.
        language: The code block's language tag.
        index: Which of the section's blocks in that language (0: the first).

    Returns:
        The code.
    """
    text = page.read_text(encoding="utf-8")
    start = text.index(f"\n## {section}\n")
    end = text.find("\n## ", start + 1)
    blocks = re.findall(rf"```{language}\n(.*?)```", text[start : end if end > 0 else None], re.S)
    assert len(blocks) > index, f"no {language} block {index} in {page.name} section {section!r}"
    return str(blocks[index])


def relative_links(page: Path) -> list[tuple[str, str]]:
    """The links of a Markdown page that point into the repository.

    Args:
        page: The Markdown file.

    Returns:
        ``(path, fragment)`` of each link outside code; the path is empty for a link into
        the page itself and the fragment empty without ``#``. Web and mail links are left
        out.
    """
    text = CODE.sub("", page.read_text(encoding="utf-8"))
    targets = LINK.findall(text) + REFERENCE.findall(text)
    links = [
        target.partition("#") for target in targets if not re.match(r"[a-z][a-z0-9+.-]*:", target)
    ]
    return [(path, fragment) for path, _, fragment in links]


def anchors(page: Path) -> set[str]:
    """The anchors of a Markdown page's headings, as GitHub makes them.

    Args:
        page: The Markdown file.

    Returns:
        Each heading lower-cased, without punctuation, spaces as hyphens; a repeated
        heading gets ``-1``, ``-2``, ...
    """
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.S | re.M)
    found: set[str] = set()
    for heading in re.findall(r"^#{1,6} +(.+?) *#*$", text, re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        candidate, repeat = slug, 0
        while candidate in found:
            repeat += 1
            candidate = f"{slug}-{repeat}"
        found.add(candidate)
    return found


BEHAVIOURS = DOCS / "behaviours.md"


@pytest.mark.episode
def test_unit_testing_example_runs_with_the_installed_plugin(pytester: pytest.Pytester) -> None:
    # A fresh directory and process, as in a user's project: the fixtures come from the
    # entry point of the installed package, with the plugin's default configuration.
    pytester.makepyfile(test_example=doc_code(BEHAVIOURS, "Unit-testing a behaviour"))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:dash")
    result.assert_outcomes(passed=2)


def test_the_custom_tree_excerpt_is_the_examples_code() -> None:
    from examples import wide_spiral

    excerpt = doc_code(BEHAVIOURS, "A tree of your own").splitlines()
    source = Path(wide_spiral.__file__).read_text(encoding="utf-8").splitlines()
    # The excerpt is the module's factory, line for line, without its docstring.
    assert [line for line in source if line in excerpt] == excerpt


@pytest.mark.episode
def test_run_tree_example_runs_with_its_observer(tmp_path: Path) -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", doc_code(BEHAVIOURS, "A tree of your own", index=1)],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "inserted inserted ['Wide Spiral 1 1']"
    assert (tmp_path / "out" / "summary.json").is_file()


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda page: page.name)
def test_every_relative_link_names_a_file_and_heading_that_exist(page: Path) -> None:
    broken = []
    for path, fragment in relative_links(page):
        target = page.parent / path if path else page
        if not target.exists():
            broken.append(f"{path}: no such file")
        elif fragment and target.suffix == ".md" and fragment not in anchors(target):
            broken.append(f"{path}#{fragment}: no such heading")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {broken}"


def _page(folder: Path, text: str) -> Path:
    page = folder / "page.md"
    page.write_text(text, encoding="utf-8")
    return page


def test_the_link_check_sees_links_and_skips_code(tmp_path: Path) -> None:
    page = _page(
        tmp_path,
        'See [a](a.md#part), ![b](img/b.png "B"), [web](https://example.org) and [here](#x).\n'
        "`[not](inline.md)`\n\n```python\nx = [1](2)\n[no](fenced.md)\n```\n\n[ref]: c.md\n",
    )
    assert relative_links(page) == [("a.md", "part"), ("img/b.png", ""), ("", "x"), ("c.md", "")]


def test_anchors_follow_githubs_headings(tmp_path: Path) -> None:
    page = _page(
        tmp_path,
        "# The tree\n\n## 5. Calibrations\n\n### `cell.ft` (kind: real)\n\n## Notes\n\n"
        "## Notes\n\n```sh\n# not a heading\n```\n",
    )
    assert anchors(page) == {"the-tree", "5-calibrations", "cellft-kind-real", "notes", "notes-1"}


def test_the_readme_is_a_front_door() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines, more than {README_MAX_LINES}: move the detail "
        "into a page of docs/ and link it"
    )


def test_the_readme_links_every_page_of_the_docs() -> None:
    linked = {(ROOT / path).resolve() for path, _ in relative_links(README) if path}
    assert PAGES, "no pages in docs/"
    unlinked = [page.name for page in PAGES if page.resolve() not in linked]
    assert not unlinked, f"docs pages the README does not link: {unlinked}"
