"""The NDT report's tables come from the CSV tables beside it, figure for figure."""

from __future__ import annotations

import csv
from pathlib import Path

from orchard_sim.viz import icp_study_tables
from orchard_sim.viz.study_tables import main, positioning_table


def write_csv(path: Path, rows: list[dict[str, object]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def test_the_positioning_table_shows_each_localizer_and_profile_in_its_unit(tmp_path) -> None:
    write_csv(
        tmp_path / "comparison.csv",
        [
            {"nav.localizer": "ndt", "loc_lateral_mean_mean": 0.0523, "loc_lateral_mean_sd": 0.022},
            {"nav.localizer": "rtk_only", "loc_lateral_mean_mean": 0.024},
        ],
    )
    write_csv(tmp_path / "ideal.csv", [{"nav.localizer": "ndt", "loc_lateral_mean_mean": 0.0316}])
    lines = positioning_table(tmp_path).splitlines()
    header, lateral = ([c.strip() for c in lines[k].strip("|").split("|")] for k in (0, 2))
    cell = dict(zip(header, lateral, strict=True))
    assert cell["ndt field"] == "5.2 ± 2.2"  # metres to cm, one digit
    assert cell["ndt ideal"] == "3.2"  # a single seed: no SD
    assert cell["rtk_only field"] == "2.4"
    assert cell["ndt_only field"] == "—"  # no such grid point


def test_a_folder_without_tables_exits_2_with_one_line(tmp_path, capsys) -> None:
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "comparison.csv" in err[0]


def test_the_committed_report_tables_are_the_csvs_tables() -> None:
    tables = Path(__file__).parents[2] / "scenarios" / "papers" / "ndt_trellis" / "tables"
    committed = (tables / "report_tables.md").read_text()
    assert positioning_table(tables) in committed


def test_the_icp_study_tables_show_each_localizer_and_the_error_over_time(tmp_path) -> None:
    write_csv(
        tmp_path / "comparison.csv",
        [
            {"nav.localizer": "sift_icp_ins", "loc_horizontal_final_mean": 0.314,
             "loc_horizontal_final_sd": 0.12, "distance_accuracy_mean": 93.98},
            {"nav.localizer": "ins_only", "loc_horizontal_final_mean": 41.2},
        ],
    )  # fmt: skip
    write_csv(
        tmp_path / "comparison_error_growth.csv",
        [
            {"nav.localizer": "sift_icp_ins", "time_s": t, "runs": 5,
             "horizontal_error_mean_m": 0.01 * t, "horizontal_error_max_m": 0.02 * t}
            for t in (0, 10, 20, 30, 40)
        ],
    )  # fmt: skip
    lines = icp_study_tables.comparison_table(tmp_path).splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    final = dict(zip(header, [c.strip() for c in lines[2].strip("|").split("|")], strict=True))
    assert final["sift_icp_ins"] == "0.31 ± 0.12" and final["ins_only"] == "41.20"
    assert final["ndt"] == "—" and final["study"] == "0.3 m"
    growth = icp_study_tables.growth_table(tmp_path).splitlines()
    assert growth[0].split("|")[1:-1] == [" localizer ", " 0 s ", " 20 s ", " 40 s "]
    assert "| sift_icp_ins | 0.00 | 0.20 | 0.40 |" in growth
    assert icp_study_tables.main([str(tmp_path / "nothing")]) == 2


def test_the_icp_obstacle_table_shows_mean_sd_and_the_worst_run(tmp_path) -> None:
    write_csv(
        tmp_path / "obstacles.csv",
        [
            {"nav.localizer": "ndt", "collisions_mean": 0.0, "collisions_sd": 0.0,
             "collisions_max": 0.0, "min_clearance_obstacles_mean": 0.51,
             "min_clearance_obstacles_sd": 0.05, "min_clearance_obstacles_min": 0.43},
        ],
    )  # fmt: skip
    lines = icp_study_tables.obstacles_table(tmp_path).splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {
        cells[0]: dict(zip(header[1:], cells[1:], strict=True))
        for cells in ([c.strip() for c in line.strip("|").split("|")] for line in lines[2:])
    }
    assert rows["collisions with anything (per run)"]["ndt"] == "0.00 ± 0.00 (max 0.00)"
    assert rows["clearance to obstacles, smallest (m)"]["ndt"] == "0.51 ± 0.05 (min 0.43)"
    assert rows["clearance to obstacles, smallest (m)"]["lio_sam"] == "—"
