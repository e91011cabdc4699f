"""The processed-area line that the simulator's truth, the monitor, export and demo all print."""

from __future__ import annotations


def format_summary(processed_m2: float, overlap_m2: float) -> str:
    """``processed 2200.0 m² (0.2200 ha), overlap 200.0 m² (9.1 %)``."""
    pct = 100.0 * overlap_m2 / processed_m2 if processed_m2 else 0.0
    return (
        f"processed {processed_m2:.1f} m² ({processed_m2 / 10_000.0:.4f} ha), "
        f"overlap {overlap_m2:.1f} m² ({pct:.1f} %)"
    )
