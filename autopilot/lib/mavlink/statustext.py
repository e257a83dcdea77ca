"""STATUSTEXT: text for the operator, cut to the message's 50 characters."""

from __future__ import annotations

import textwrap

STATUSTEXT_LEN = 50  # STATUSTEXT.text is char[50]
STATUSTEXT_MAX_CHUNKS = 3


def split_statustext(text: str, width: int = STATUSTEXT_LEN,
                     max_chunks: int = STATUSTEXT_MAX_CHUNKS) -> list[str]:
    """Text cut into lines of at most width ASCII characters, at word boundaries where possible.

    Each line goes out as its own STATUSTEXT (id 0), so every ground station shows it as it
    arrives. Past max_chunks lines the last one ends in '...'.
    """
    ascii_text = text.encode("ascii", errors="replace").decode("ascii")
    lines = textwrap.wrap(ascii_text, width=width, break_long_words=True,
                          break_on_hyphens=False) or [""]
    if len(lines) > max_chunks:
        lines = lines[:max_chunks]
        lines[-1] = lines[-1][: width - 3].rstrip() + "..."
    return lines
