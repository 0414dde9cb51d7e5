"""The vector map: built from surveyed alleys, saved and read as CSV, and planned on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nav_stack.messages import Extrinsics, Mission, NavContext
from nav_stack.planning import MAX_TURN_ALLEYS
from nav_stack.planning.planners import PointToPointPlanner, SerpentinePlanner
from nav_stack.planning.vector_map import VectorMap, VectorMapError
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.survey import surveyed_vector_map
from tests.conftest import small_orchard


def context() -> NavContext:
    mount = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    return NavContext((34.3, 108.07, 450.0), np.array([0.0, 2.8e-5, -4.4e-5]), mount, mount)


def straight_alleys(n: int = 3, length_m: float = 20.0, spacing_m: float = 6.0) -> VectorMap:
    x = np.linspace(0.0, length_m, int(length_m / 0.5) + 1)
    lines = [np.column_stack([x, np.full_like(x, spacing_m * (i + 0.5)), 0 * x]) for i in range(n)]
    return VectorMap.from_alleys(lines, [np.zeros_like(x)] * n, [0.5 * spacing_m] * n)


def test_alleys_run_both_ways_and_u_turns_join_every_pair_of_alleys() -> None:
    vmap = straight_alleys(3)
    assert vmap.n_alleys == 3
    forward, back = vmap.alley_lanes(1, True), vmap.alley_lanes(1, False)
    assert len(forward) == len(back) == 40
    np.testing.assert_allclose(vmap.dt_dir_rad[forward], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(vmap.dt_dir_rad[back]), np.pi, atol=1e-9)
    # At the far end of alley 1, the way on is a U-turn to alley 0 or alley 2.
    after = vmap.successors(forward[-1])
    assert len(after) == 2 and all(vmap.lane_kind[k] == "uturn" for k in after)
    # Each end joins each ordered pair of alleys: 2 ends x 3 x 2.
    starts = vmap.lane_kind == "uturn"
    first_uturn_lanes = [k for k in np.flatnonzero(starts) if vmap.lane_blid[k] == 0]
    assert len(first_uturn_lanes) == 12


def test_u_turns_join_alleys_at_most_ten_apart_and_a_farther_route_is_refused() -> None:
    vmap = straight_alleys(14, length_m=6.0)
    starts = vmap.lane_kind == "uturn"
    first_uturn_lanes = [k for k in np.flatnonzero(starts) if vmap.lane_blid[k] == 0]
    pairs = sum(1 for a in range(14) for b in range(14) if 0 < abs(a - b) <= MAX_TURN_ALLEYS)
    assert MAX_TURN_ALLEYS == 10 and pairs < 14 * 13
    assert len(first_uturn_lanes) == 2 * pairs
    planner = SerpentinePlanner(context())
    path = planner.plan(vmap, (0.0, 3.0, 0.0), Mission(alleys=(0, 10)))
    assert path.points_xy_m[:, 1].max() == pytest.approx(6.0 * 10.5, abs=1e-6)
    with pytest.raises(ValueError, match="alleys 0 and 11 are 11 apart"):
        planner.plan(vmap, (0.0, 3.0, 0.0), Mission(alleys=(0, 11)))


def test_csv_round_trip_keeps_every_table(tmp_path: Path) -> None:
    vmap = straight_alleys(2)
    vmap.save(tmp_path / "map")
    assert sorted(p.name for p in (tmp_path / "map").iterdir()) == [
        "dtlane.csv",
        "lane.csv",
        "node.csv",
        "point.csv",
    ]
    back = VectorMap.load(tmp_path / "map")
    np.testing.assert_allclose(back.point_xyz_m, vmap.point_xyz_m, atol=1e-4)
    for name in ("node_pid", "lane_bnid", "lane_fnid", "lane_blid", "lane_flid", "lane_alley"):
        np.testing.assert_array_equal(getattr(back, name), getattr(vmap, name))
    assert list(back.lane_kind) == list(vmap.lane_kind)
    np.testing.assert_allclose(back.dt_dir_rad, vmap.dt_dir_rad, atol=1e-6)


def test_a_bad_table_names_file_line_and_field(tmp_path: Path) -> None:
    straight_alleys(2).save(tmp_path)
    lane = tmp_path / "lane.csv"
    lines = lane.read_text().splitlines()
    cells = lines[3].split(",")
    cells[5] = "99999"  # fnid: no such node
    lines[3] = ",".join(cells)
    lane.write_text("\n".join(lines) + "\n")
    with pytest.raises(VectorMapError, match=r"lane\.csv: line 4: fnid = '99999': no such id"):
        VectorMap.load(tmp_path)
    (tmp_path / "point.csv").write_text("pid,x_m,y_m,z_m\n1,abc,0,0\n")
    with pytest.raises(VectorMapError, match=r"point\.csv: line 2: x_m = 'abc': not a number"):
        VectorMap.load(tmp_path)


def test_serpentine_covers_the_alleys_in_order_with_slow_u_turns() -> None:
    vmap = straight_alleys(3)
    path = SerpentinePlanner(context()).plan(vmap, (0.0, 3.0, 0.0), Mission(alleys=(0, 1, 2)))
    # Three 20 m alleys and two U-turns of radius 3 m with no straight crossing.
    assert path.length_m == pytest.approx(3 * 20.0 + 2 * np.pi * 3.0, rel=0.01)
    np.testing.assert_allclose(path.points_xy_m[-1], [20.0, 15.0], atol=1e-6)
    turn = path.in_turn
    assert 0.1 < turn.mean() < 0.3
    assert path.speed_mps[turn].max() <= 0.5 + 1e-9  # the context's turn speed
    assert path.speed_mps[~turn].max() == pytest.approx(1.0)
    assert path.speed_mps[-1] == 0.0
    # The planned time: 60 m at 1 m/s, 19 m at 0.5 m/s, plus the slowing down.
    assert path.planned_duration_s() == pytest.approx(60.0 + 6 * np.pi / 0.5, rel=0.05)


def test_serpentine_starts_from_the_nearer_end_and_refuses_unknown_alleys() -> None:
    vmap = straight_alleys(2)
    path = SerpentinePlanner(context()).plan(vmap, (20.0, 3.0, np.pi), Mission(alleys=(0, 1)))
    np.testing.assert_allclose(path.points_xy_m[0], [20.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(path.points_xy_m[-1], [20.0, 9.0], atol=1e-6)
    with pytest.raises(ValueError, match="alley 5 is not in the map"):
        SerpentinePlanner(context()).plan(vmap, (0.0, 3.0, 0.0), Mission(alleys=(5,)))


def test_point_to_point_takes_the_shortest_way_through_the_headland() -> None:
    vmap = straight_alleys(3)
    path = PointToPointPlanner(context()).plan(
        vmap, (2.0, 3.0, 0.0), Mission(goal_xy_m=(10.0, 15.0))
    )
    np.testing.assert_allclose(path.points_xy_m[-1], [10.0, 15.0], atol=0.3)
    # Along alley 0 to its end, across two alleys (radius 3 m turns with a 6 m crossing),
    # back 10 m along alley 2.
    expected = 18.0 + (np.pi * 3.0 + 6.0) + 10.0
    assert path.length_m == pytest.approx(expected, rel=0.03)
    with pytest.raises(ValueError, match="needs a goal"):
        PointToPointPlanner(context()).plan(vmap, (2.0, 3.0, 0.0), Mission())


def test_surveyed_map_carries_the_survey_error_and_not_the_truth() -> None:
    layout = generate_layout(small_orchard(position_jitter_m=0.0), np.random.default_rng(0))
    exact = surveyed_vector_map(layout, 0.0, np.random.default_rng(1))
    noisy = [surveyed_vector_map(layout, 0.05, np.random.default_rng(s)) for s in (1, 2)]
    lane = layout.lanes[0].points_xy_m
    first = exact.alley_lanes(0, True)
    nodes = exact.node_xy(np.append(exact.lane_bnid[first], exact.lane_fnid[first[-1]]))
    np.testing.assert_allclose(nodes, lane, atol=1e-9)
    offsets = []
    for vmap in noisy:
        chain = vmap.alley_lanes(0, True)
        pts = vmap.node_xy(np.append(vmap.lane_bnid[chain], vmap.lane_fnid[chain[-1]]))
        offsets.append(np.abs(pts[:, 1] - lane[:, 1]).mean())
    # Midpoints of two post lines, each post off by 5 cm per axis: centimetres, not zero.
    assert all(0.003 < o < 0.05 for o in offsets)
    assert offsets[0] != offsets[1]
