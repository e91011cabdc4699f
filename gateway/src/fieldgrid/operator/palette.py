"""The coverage colours, one set for the operator's terminal and the exported PNG.

Keyed by the coverage summary cell state (docs/summaries.md: 0 not processed, 1 processed
once, 2 overlap). The terminal draws them as truecolor; the PNG as the same RGB values, so an
operator who knows the cab's map reads the exported one without a second key.
"""

from __future__ import annotations

COVERAGE_COLOURS = {0: "#262626", 1: "#2e9d4a", 2: "#d03a2a"}
"""State -> ``#rrggbb``."""
COVERAGE_LABELS = {0: "not processed", 1: "processed once", 2: "overlap (2+ passes)"}
"""State -> the words of the colour key."""


def rgba(colour: str, alpha: int = 255) -> tuple[int, int, int, int]:
    """``#rrggbb`` as an RGBA tuple."""
    value = int(colour.lstrip("#"), 16)
    return (value >> 16) & 0xFF, (value >> 8) & 0xFF, value & 0xFF, alpha
