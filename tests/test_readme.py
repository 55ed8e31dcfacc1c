"""The README's examples run as they are written."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_code(section: str, language: str = "python", index: int = 0) -> str:
    """A code block of a README section.

    Args:
        section: The section's heading, without the ``##``.
        language: The code block's language tag.
        index: Which of the section's blocks in that language (0: the first).

    Returns:
        The code.
    """
    text = README.read_text(encoding="utf-8")
    start = text.index(f"\n## {section}\n")
    end = text.find("\n## ", start + 1)
    blocks = re.findall(rf"```{language}\n(.*?)```", text[start : end if end > 0 else None], re.S)
    assert len(blocks) > index, f"no {language} block {index} in README section {section!r}"
    return str(blocks[index])


@pytest.mark.episode
def test_unit_testing_example_runs_with_the_installed_plugin(pytester: pytest.Pytester) -> None:
    # A fresh directory and process, as in a user's project: the fixtures come from the
    # entry point of the installed package, with the plugin's default configuration.
    pytester.makepyfile(test_example=readme_code("Unit-testing a behaviour"))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:dash")
    result.assert_outcomes(passed=2)


def test_the_custom_tree_excerpt_is_the_examples_code() -> None:
    from examples import wide_spiral

    excerpt = readme_code("A tree of your own").splitlines()
    source = Path(wide_spiral.__file__).read_text(encoding="utf-8").splitlines()
    # The excerpt is the module's factory, line for line, without its docstring.
    assert [line for line in source if line in excerpt] == excerpt


@pytest.mark.episode
def test_run_tree_example_runs_with_its_observer(tmp_path: Path) -> None:
    import subprocess
    import sys

    repo = README.parent
    done = subprocess.run(
        [sys.executable, "-c", readme_code("A tree of your own", index=1)],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(repo)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "inserted inserted ['Wide Spiral 1 1']"
    assert (tmp_path / "out" / "summary.json").is_file()
