"""The README reads once through: every heading and every paragraph of some length appears
once (an edit that pasted a section twice would leave the copy behind, out of step)."""

from __future__ import annotations

import collections
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def repeated(text: str) -> list[str]:
    """Headings, and paragraphs of 120 characters or more, that occur more than once."""
    headings = [line for line in text.splitlines() if line.startswith("#")]
    paragraphs = [p.strip() for p in text.split("\n\n") if len(p.strip()) >= 120]
    counts = collections.Counter(headings + paragraphs)
    return [item[:80] for item, n in counts.items() if n > 1]


def test_readme_has_no_repeated_sections():
    assert repeated(README) == []


def test_a_pasted_copy_is_found():
    section = README[README.index("## Detection"):README.index("## Analysis workers")]
    assert repeated(README + "\n\n" + section)
