"""Every relative link of the READMEs and docs/ leads somewhere: the file exists, and a `#anchor`
names a heading of it, as GitHub makes anchors from headings (so moving a section between pages
cannot leave a link behind)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CODE_BLOCK = re.compile(r"^```.*?^```", flags=re.S | re.M)
LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives the headings of a page: lower case, punctuation but `-` and `_`
    dropped, spaces as `-`, and `-1`, `-2`, ... after a heading that came before."""
    seen: dict[str, int] = {}
    for heading in re.findall(r"^#{1,6} (.+?)\s*$", CODE_BLOCK.sub("", markdown), flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        if count:
            seen[f"{slug}-{count}"] = 1
    return set(seen)


def links(page: Path) -> list[str]:
    """The page's relative link targets, outside code blocks."""
    return [t for t in LINK.findall(CODE_BLOCK.sub("", page.read_text())) if not re.match(r"[a-z]+:", t)]


def test_anchors_are_made_as_github_makes_them() -> None:
    page = "# Wick.*\n## On a world of the paper's proportions\n```\n# not a heading\n```\n## Wick.*\n"
    assert anchors(page) == {"wick", "on-a-world-of-the-papers-proportions", "wick-1"}


def test_links_are_found_outside_code_blocks(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text('[a](a.md#x) and [web](https://example.org) and [t](c.md "title")\n```\n[b](b.md)\n```\n')
    assert links(page) == ["a.md#x", "c.md"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_leads_somewhere(page: Path) -> None:
    broken = []
    for target in links(page):
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        if not linked.exists():
            broken.append(f"{target}: no such file")
        elif anchor and linked.suffix == ".md" and anchor not in anchors(linked.read_text()):
            broken.append(f"{target}: no heading of {linked.name} makes that anchor")
    assert not broken, broken
