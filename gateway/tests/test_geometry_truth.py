"""Kinematics of the path and the ground-truth areas."""

from __future__ import annotations

import math

import pytest

from fieldgrid.area import format_summary
from fieldgrid.sim.geometry import (
    Arc,
    Implement,
    Pose,
    Segment,
    Straight,
    all_on,
    end_pose,
    place,
    section_mask,
)
from fieldgrid.sim.scenarios import field_scenario, get_scenario
from fieldgrid.sim.truth import compute_truth


def _close(pose: Pose, x: float, y: float, heading: float) -> None:
    assert pose.x == pytest.approx(x, abs=1e-9)
    assert pose.y == pytest.approx(y, abs=1e-9)
    assert math.remainder(pose.heading - heading, math.tau) == pytest.approx(0.0, abs=1e-12)


def test_straight_north_from_origin() -> None:
    _close(end_pose([Straight(100.0)]), 0.0, 100.0, 0.0)


def test_turns() -> None:
    _close(end_pose([Arc(5.0, math.pi / 2, "right")]), 5.0, 5.0, math.pi / 2)  # now east
    _close(end_pose([Arc(5.0, math.pi / 2, "left")]), -5.0, 5.0, -math.pi / 2)  # now west
    # quarter of the way along a right arc: on the circle around (5, 0)
    pose = Arc(5.0, math.pi, "right").pose_at(Pose(), 5.0 * math.pi / 4)
    assert math.hypot(pose.x - 5.0, pose.y) == pytest.approx(5.0)


def test_field_positions() -> None:
    phases = field_scenario().phases
    after = [end_pose([s for p in phases[:n] for s in p.segments]) for n in range(1, 6)]
    _close(after[0], 0.0, 100.0, 0.0)
    _close(after[1], 10.0, 100.0, math.pi)  # pass 1 + U-turn right: (10, 100) heading south
    _close(after[2], 10.0, 0.0, math.pi)
    _close(after[3], 22.0, 0.0, 0.0)
    _close(after[4], 22.0, 100.0, 0.0)


def test_return_pass_overlaps_by_exactly_two_metres() -> None:
    implement = Implement()
    placed = place(field_scenario().segments)
    pass1 = implement.line(placed[0].start, -6.0, 6.0)
    pass2 = implement.line(placed[2].start, -6.0, 6.0)
    xs1 = sorted(p[0] for p in pass1)
    xs2 = sorted(p[0] for p in pass2)
    assert xs1 == pytest.approx([-6.0, 6.0])
    assert xs2 == pytest.approx([4.0, 16.0])
    assert min(xs1[1], xs2[1]) - max(xs1[0], xs2[0]) == pytest.approx(2.0)
    # heading south, section 1 (leftmost) is on the east side
    left_end = implement.line(placed[2].start, -6.0, -4.5)[0]
    assert left_end[0] == pytest.approx(16.0)


def test_section_runs_and_masks() -> None:
    implement = Implement()
    assert all_on() == 0xFF
    assert section_mask(1, 2, 3, 4) == 0x0F
    assert list(implement.section_runs(0xFF)) == [(-6.0, 6.0)]
    assert list(implement.section_runs(0xF0)) == [(0.0, 6.0)]
    assert list(implement.section_runs(0b1000_0001)) == [(-6.0, -4.5), (4.5, 6.0)]
    with pytest.raises(ValueError, match="from 1"):
        section_mask(0)


@pytest.mark.parametrize(
    ("phases", "processed", "overlap"),
    [
        (1, 1200.0, 0.0),
        (2, 1200.0, 0.0),
        (3, 2200.0, 200.0),
        (4, 2200.0, 200.0),
        (5, 3100.0, 200.0),
    ],
)
def test_field_truth(phases: int, processed: float, overlap: float) -> None:
    truth = field_scenario().first(phases).truth()
    assert truth.processed_m2 == pytest.approx(processed, abs=1e-6)
    assert truth.overlap_m2 == pytest.approx(overlap, abs=1e-6)


def test_pass_three_alone_is_900() -> None:
    scenario = field_scenario()
    truth = compute_truth(scenario.phases[4].segments, start=Pose(22.0, 0.0, 0.0))
    assert truth.processed_m2 == pytest.approx(900.0, abs=1e-6)
    assert truth.overlap_m2 == pytest.approx(0.0, abs=1e-9)


def test_arc_truth_is_an_annulus_sector() -> None:
    truth = compute_truth([Arc(10.0, math.pi / 2, "left", all_on())])
    assert truth.processed_m2 == pytest.approx(math.pi / 4 * (16**2 - 4**2), rel=1e-3)
    assert truth.overlap_m2 == pytest.approx(0.0, abs=1e-6)


def test_tight_turn_sweeps_both_sides_of_the_centre() -> None:
    # radius 3 < half width 6: the inner sections sweep backwards around the centre
    truth = compute_truth([Arc(3.0, math.pi, "right", all_on())])
    assert truth.processed_m2 == pytest.approx(math.pi * (81 + 9) / 2, rel=1e-3)
    assert truth.overlap_m2 == pytest.approx(0.0, abs=1e-6)


def test_driving_back_over_a_pass_is_overlap() -> None:
    segments: list[Segment] = [
        Straight(50.0, all_on()),
        Arc(1e-9, math.pi, "right"),
        Straight(50.0, all_on()),
    ]
    truth = compute_truth(segments)
    assert truth.processed_m2 == pytest.approx(600.0, abs=1e-3)
    assert truth.overlap_m2 == pytest.approx(600.0, abs=1e-3)


def test_offset_implement() -> None:
    # behind the reference point: a straight pass covers the same area, shifted back
    implement = Implement(offset_m=3.0)
    assert compute_truth([Straight(100.0, all_on())], implement).processed_m2 == pytest.approx(
        1200.0
    )
    line = implement.line(Pose(), -6.0, 6.0)
    assert line[0][1] == pytest.approx(-3.0)
    # a rigid line turning about a centre sweeps angle/2 * (r_max² - r_min²): the same
    # 188.5 m² for the offset line (r² = (10 - l)² + 3²) as for the centred one
    behind = compute_truth([Arc(10.0, math.pi / 2, "right", all_on())], implement)
    assert behind.processed_m2 == pytest.approx(math.pi / 4 * (16**2 - 4**2), rel=1e-3)


def test_straight_scenario_and_summary() -> None:
    truth = get_scenario("straight", length_m=10.0).truth()
    assert truth.processed_m2 == pytest.approx(120.0)
    assert truth.summary() == "processed 120.0 m² (0.0120 ha), overlap 0.0 m² (0.0 %)"
    assert format_summary(2200.0, 200.0) == (
        "processed 2200.0 m² (0.2200 ha), overlap 200.0 m² (9.1 %)"
    )
    with pytest.raises(KeyError):
        get_scenario("nope")
