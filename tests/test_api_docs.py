"""docs/api.md: every example runs and prints what the page says (its ```python blocks as doctests)."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

pytest.importorskip("torch_geometric")  # the page's PyG section

API_PAGE = Path(__file__).resolve().parent.parent / "docs" / "api.md"


def page_examples(text: str) -> str:
    """The page's ```python blocks, joined in order: one doctest session (line numbers kept)."""
    out = [""] * text.count("\n")
    for block in re.finditer(r"^```python\n(.*?)^```$", text, flags=re.S | re.M):
        first = text.count("\n", 0, block.start(1))
        for i, line in enumerate(block.group(1).splitlines()):
            out[first + i] = line
    return "\n".join(out) + "\n"


@pytest.mark.usefixtures("one_torch_thread")
def test_api_page_examples_run_as_doctests() -> None:
    text = API_PAGE.read_text()
    test = doctest.DocTestParser().get_doctest(page_examples(text), {}, "docs/api.md", str(API_PAGE), 0)
    assert len(test.examples) >= 40 and text.count("```python") >= 10
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.summarize(verbose=False).failed == 0


def test_a_wrong_example_fails() -> None:
    bad = page_examples("text\n```python\n>>> 1 + 1\n3\n```\n")
    runner = doctest.DocTestRunner()
    runner.run(doctest.DocTestParser().get_doctest(bad, {}, "bad", "bad", 0), out=lambda _: None)
    assert runner.summarize(verbose=False).failed == 1
