# SPDX-License-Identifier: GPL-3.0-or-later
"""bench/readme_section.py: one writer for every generated README section (pure)."""

from __future__ import annotations

import pytest
from pixel_displacement.bench import readme_section


def test_a_section_is_replaced_alone_and_idempotently():
    text = "intro\n<!-- a:begin -->\nold\n<!-- a:end -->\nmiddle\n<!-- b:begin -->\nkeep\n<!-- b:end -->\n"
    new = readme_section.replace_section(text, "a", "| new |\n\n")
    assert (
        new
        == "intro\n<!-- a:begin -->\n| new |\n<!-- a:end -->\nmiddle\n<!-- b:begin -->\nkeep\n<!-- b:end -->\n"
    )
    assert readme_section.replace_section(new, "a", "| new |") == new


@pytest.mark.parametrize(
    "text",
    ["no markers", "<!-- a:begin --> <!-- a:begin --> <!-- a:end -->", "<!-- a:end --> <!-- a:begin -->"],
)
def test_missing_doubled_or_swapped_markers_are_refused(text):
    with pytest.raises(ValueError, match="a:begin"):
        readme_section.replace_section(text, "a", "x")


def test_every_generated_section_of_the_readme_has_its_pair():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    for name in ("bench", "stages", "accuracy", "curved_cost", "viewport", "map_size_cost", "replay_fetches"):
        begin, end = readme_section.markers(name)
        assert readme.count(begin) == 1 and readme.count(end) == 1, name
