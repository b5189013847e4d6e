"""The docs speak of the repository only: every relative link of README.md and docs/ names a
file inside it, and no page points at a file outside it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
UP = re.compile(r"(?<![\w./-])((?:\.\./)+[\w./-]+)")  # a ../ path in the text, linked or not
FENCED = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)  # shell sessions: their paths are the machine's


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_is_a_file_of_the_repository(page):
    text = page.read_text()
    for target in LINK.findall(text) + UP.findall(FENCED.sub("", text)):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a web address or an anchor of the same page
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.is_relative_to(ROOT), f"{page.name}: {target} is outside the repository"
        assert path.exists(), f"{page.name}: {target} does not exist"
