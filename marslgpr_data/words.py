"""How messages word what they count: one rule for the library's warnings and the CLI's lines."""

from __future__ import annotations


def plural(n: int, word: str, plural_word: str | None = None) -> str:
    """A count and its noun: ``1 GPR trace``, ``2 GPR traces``; ``plural_word`` when adding an s is wrong."""
    return f"{n} {word}" if n == 1 else f"{n} {plural_word or word + 's'}"
