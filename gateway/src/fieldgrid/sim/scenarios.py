"""Built-in scenarios: named phases of path segments for the simulator and the truth.

``field``: pass 1 100 m north all sections on (1200 m²); U-turn right r = 5 m, sections off;
pass 2 100 m south all on, overlapping pass 1 by 2 m (200 m²); U-turn left r = 6 m, off;
pass 3 100 m north with sections 1-4 off for the middle 50 m (900 m²); stop.
Truth of all five phases: processed 3100 m², overlap 200 m².

``straight``: one pass of ``length_m`` north, all sections on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from fieldgrid.errors import InvalidValueError
from fieldgrid.sim.geometry import ALL_OFF, Arc, Implement, Segment, Straight, all_on, section_mask
from fieldgrid.sim.truth import Truth, compute_truth


@dataclass(frozen=True, slots=True)
class Phase:
    """A named part of a scenario."""

    name: str
    segments: tuple[Segment, ...]


@dataclass(frozen=True, slots=True)
class Scenario:
    """Phases driven one after another from the origin, heading north."""

    name: str
    phases: tuple[Phase, ...]
    implement: Implement = field(default_factory=Implement)

    @property
    def segments(self) -> list[Segment]:
        """All segments in driving order."""
        return [segment for phase in self.phases for segment in phase.segments]

    def first(self, count: int) -> Scenario:
        """The scenario cut to its first ``count`` phases. Raises ValueError if count < 1."""
        if count < 1:
            raise InvalidValueError("a scenario needs at least one phase")
        return Scenario(self.name, self.phases[:count], self.implement)

    def truth(self, *, resolution_m: float = 0.01) -> Truth:
        """Truth of the whole scenario (see :func:`fieldgrid.sim.truth.compute_truth`)."""
        return compute_truth(self.segments, self.implement, resolution_m=resolution_m)


def field_scenario(implement: Implement | None = None) -> Scenario:
    """Three 100 m passes with two headland U-turns (see the module docstring)."""
    implement = implement or Implement()
    on = all_on(implement.sections)
    right_half = on & ~section_mask(1, 2, 3, 4)
    return Scenario(
        "field",
        (
            Phase("pass 1 north, all sections on", (Straight(100.0, on),)),
            Phase("U-turn right r=5 m, sections off", (Arc(5.0, math.pi, "right", ALL_OFF),)),
            Phase("pass 2 south, all on (2 m overlap)", (Straight(100.0, on),)),
            Phase("U-turn left r=6 m, sections off", (Arc(6.0, math.pi, "left", ALL_OFF),)),
            Phase(
                "pass 3 north, sections 1-4 off for the middle 50 m",
                (Straight(25.0, on), Straight(50.0, right_half), Straight(25.0, on)),
            ),
        ),
        implement,
    )


def straight_scenario(length_m: float = 100.0, implement: Implement | None = None) -> Scenario:
    """One pass north of ``length_m`` with all sections on."""
    implement = implement or Implement()
    return Scenario(
        "straight",
        (
            Phase(
                f"pass {length_m:g} m north, all on",
                (Straight(length_m, all_on(implement.sections)),),
            ),
        ),
        implement,
    )


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "field": field_scenario,
    "straight": straight_scenario,
}


def get_scenario(name: str, **kwargs: float) -> Scenario:
    """Build the built-in scenario ``name``. Raises KeyError for an unknown name."""
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    return SCENARIOS[name](**kwargs)
