"""Every kind of bad input the command line takes: exit 2, one line naming it, nothing written.

Issue 17's corpus: each case writes its input files into a fresh folder, runs the command,
and asserts the promised behaviour for a user who made a mistake: exit status 2, exactly one
line on stderr starting ``orchard-sim: error:``, the file named in it (for an option, the
option) with a fragment of the field and value, no traceback, and no new, changed or removed
file or folder anywhere in the case's folder. Commands go through ``orchard_sim.cli.main``,
the console script's entry point (which turns click's usage errors into that line too).

A case's files are written as given: ``{d}`` in a text is replaced by the case's folder, a
``bytes`` value is written raw. Valid inputs to build bad ones from are at the top.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from orchard_sim.cli import main
from tests.test_cli import SMALL as BASE  # a 3 x 5 orchard, alleys 1 then 0

SURVEY_HEADER = "kind,row,index,x_m,y_m\n"


def survey(rows: list[str]) -> str:
    """A survey CSV: the header and ``rows``."""
    return SURVEY_HEADER + "".join(f"{r}\n" for r in rows)


GOOD_SURVEY = [
    *(f"post,{r},{i},{6 * i},{4 * r}" for r in range(3) for i in range(3)),
    *(f"tree,{r},{i},{6 * i + 3},{4 * r}" for r in range(3) for i in range(2)),
]


def with_survey(name: str = "s.csv") -> str:
    """The base scenario built from the survey file ``name`` in the case's folder."""
    return BASE.replace("  n_rows: 3\n", f"  n_rows: 3\n  survey_path: {{d}}/{name}\n")


def gate(body: str) -> str:
    return f"name: g\nscenario: {{d}}/base.yaml\nseeds: [0]\n{body}"


CRITERION = "criteria:\n  - {metric: collisions, op: '==', bound: 0, over: max}\n"

# (id, files, command line, the file the line must name, a fragment of the line)
CASES: list[tuple[str, dict[str, str | bytes], list[str], str, str]] = [
    # --- scenarios: syntax and encoding
    ("yaml-syntax", {"s.yaml": "orchard: {n_rows: 3\n"}, ["run"], "s.yaml", "s.yaml:"),
    (
        "yaml-tab",
        {"s.yaml": "orchard:\n\tn_rows: 3\n"},
        ["run"],
        "s.yaml",
        "not valid YAML at line 2",
    ),
    ("not-utf8", {"s.yaml": b"name: \xff\xfe\n"}, ["run"], "s.yaml", "not UTF-8"),
    ("utf16-bom", {"s.yaml": "name: x\n".encode("utf-16")}, ["run"], "s.yaml", "not UTF-8"),
    ("nul-byte", {"s.yaml": b"name: a\x00b\n"}, ["run"], "s.yaml", "s.yaml"),
    ("duplicate-key", {"s.yaml": BASE + "seed: 3\n"}, ["run"], "s.yaml", "duplicate key 'seed'"),
    (
        "alias-bomb",
        {"s.yaml": "a: &a [x, x, x, x]\nb: &b [*a, *a, *a, *a]\nc: [*b, *b, *b, *b]\n"},
        ["run"],
        "s.yaml",
        "aliases",
    ),
    ("top-list", {"s.yaml": "- orchard\n- robot\n"}, ["run"], "s.yaml", "mapping"),
    ("top-scalar", {"s.yaml": "42\n"}, ["run"], "s.yaml", "mapping"),
    ("empty-file", {"s.yaml": ""}, ["run"], "s.yaml", "empty"),
    ("huge-value", {"s.yaml": "name: " + "x" * 200_000 + "\n"}, ["run"], "s.yaml", "name"),
    # --- scenarios: a section or value of the wrong shape
    ("section-scalar", {"s.yaml": "orchard: 5\n"}, ["run"], "s.yaml", "orchard = 5"),
    ("section-list", {"s.yaml": "robot: [1, 2]\n"}, ["run"], "s.yaml", "robot = [1, 2]"),
    ("nested-scalar", {"s.yaml": "orchard:\n  tree: 3\n"}, ["run"], "s.yaml", "orchard.tree = 3"),
    ("unknown-section", {"s.yaml": "orchad: {}\n"}, ["run"], "s.yaml", "orchad"),
    ("unknown-field", {"s.yaml": "robot:\n  sped: 1\n"}, ["run"], "s.yaml", "robot.sped"),
    ("string-number", {"s.yaml": "robot:\n  speed_mps: '1.0'\n"}, ["run"], "s.yaml", "speed_mps"),
    ("bool-number", {"s.yaml": "seed: true\n"}, ["run"], "s.yaml", "seed = True"),
    (
        "number-bool",
        {"s.yaml": "sensors:\n  lidar:\n    enabled: 1\n"},
        ["run"],
        "s.yaml",
        "enabled = 1",
    ),
    ("nan", {"s.yaml": "orchard:\n  row_heading_deg: .nan\n"}, ["run"], "s.yaml", "= nan"),
    ("inf", {"s.yaml": "orchard:\n  tree_spacing_m: .inf\n"}, ["run"], "s.yaml", "= inf"),
    ("neg-inf", {"s.yaml": "robot:\n  speed_mps: -.inf\n"}, ["run"], "s.yaml", "= -inf"),
    ("negative", {"s.yaml": "orchard:\n  row_spacing_m: -1\n"}, ["run"], "s.yaml", "= -1"),
    ("zero-rows", {"s.yaml": "orchard:\n  n_rows: 0\n"}, ["run"], "s.yaml", "n_rows = 0"),
    ("huge-int", {"s.yaml": "seed: 1" + "0" * 40 + "\n"}, ["run"], "s.yaml", "seed"),
    ("bad-tuple", {"s.yaml": "route:\n  alleys: [a]\n"}, ["run"], "s.yaml", "route.alleys"),
    (
        "bad-control-rate",
        {"s.yaml": "sim:\n  control_rate_hz: 33\n"},
        ["run"],
        "s.yaml",
        "control_rate_hz = 33",
    ),
    # --- scenarios: combinations, including with defaults
    (
        "lidar-columns",
        {"s.yaml": "sensors:\n  lidar:\n    columns: 1801\n"},
        ["run"],
        "s.yaml",
        "pose_groups = 90: must divide columns (1801)",
    ),
    (
        "physics-step",
        {"s.yaml": "sim:\n  physics_step_s: 0.003\n"},
        ["run"],
        "s.yaml",
        "physics steps of 0.003 s",
    ),
    (
        "tiny-physics-step",
        {"s.yaml": "sim:\n  physics_step_s: 1.0e-6\n"},
        ["run"],
        "s.yaml",
        "physics_step_s",
    ),
    (
        "trellis-below-wires",
        {"s.yaml": "orchard:\n  trellis:\n    top_height_m: 1.0\n"},
        ["run"],
        "s.yaml",
        "and the top (1.0 m)",
    ),
    (
        "tree-below-fork",
        {"s.yaml": "orchard:\n  tree:\n    height_m: 0.3\n"},
        ["run"],
        "s.yaml",
        "tree's height (0.3 m)",
    ),
    (
        "too-many-trees",
        {"s.yaml": "orchard: {n_rows: 200, trees_per_row: 1000}\n"},
        ["run"],
        "s.yaml",
        "orchard",
    ),
    (
        "too-many-tags",
        {"s.yaml": "orchard: {n_rows: 10, trees_per_row: 60}\n"},
        ["run"],
        "s.yaml",
        "orchard.tags",
    ),
    (
        "route-alley",
        {"s.yaml": BASE.replace("alleys: [1, 0]", "alleys: [7]")},
        ["run"],
        "s.yaml",
        "alley 7",
    ),
    (
        "obstacle-nan",
        {"s.yaml": "obstacles:\n  - {kind: box, alley: 0, along_m: .nan}\n"},
        ["run"],
        "s.yaml",
        "along_m = nan",
    ),
    (
        "fault-kind",
        {"s.yaml": "faults:\n  - {kind: meteor, start_s: 1}\n"},
        ["run"],
        "s.yaml",
        "faults",
    ),
    (
        "fault-duration",
        {"s.yaml": "faults:\n  - {kind: gnss_outage, start_s: 1, duration_s: -2}\n"},
        ["run"],
        "s.yaml",
        "duration_s = -2",
    ),
    # --- scenarios: the nav stack's components and their parameters
    (
        "unknown-localizer",
        {"s.yaml": "nav:\n  localizer: magic\n"},
        ["run"],
        "s.yaml",
        "nav.localizer = 'magic'",
    ),
    (
        "unknown-param",
        {"s.yaml": "nav:\n  localizer_params: {warp: 3}\n"},
        ["run"],
        "s.yaml",
        "warp",
    ),
    (
        "param-type",
        {"s.yaml": "nav:\n  controller_params: {lookahead_gain_s: fast}\n"},
        ["run"],
        "s.yaml",
        "lookahead_gain_s",
    ),
    (
        "param-value",
        {"s.yaml": "nav:\n  controller_params: {max_position_sd_m: -1.0}\n"},
        ["run"],
        "s.yaml",
        "max_position_sd_m = -1.0",
    ),
    # --- files a scenario names
    ("survey-missing", {"s.yaml": with_survey("nope.csv")}, ["run"], "nope.csv", "cannot read"),
    (
        "survey-not-utf8",
        {"s.yaml": with_survey(), "s.csv": SURVEY_HEADER.encode() + b"\xff\n"},
        ["run"],
        "s.csv",
        "not UTF-8",
    ),
    (
        "survey-no-column",
        {"s.yaml": with_survey(), "s.csv": "kind,row,x_m,y_m\n"},
        ["run"],
        "s.csv",
        "missing column",
    ),
    (
        "survey-bad-number",
        {"s.yaml": with_survey(), "s.csv": survey(["post,0,0,0,zero"])},
        ["run"],
        "s.csv",
        "y_m = 'zero'",
    ),
    (
        "survey-nan",
        {"s.yaml": with_survey(), "s.csv": survey([*GOOD_SURVEY, "post,0,9,nan,0"])},
        ["run"],
        "s.csv",
        "x_m = 'nan'",
    ),
    (
        "survey-absurd",
        {"s.yaml": with_survey(), "s.csv": survey([*GOOD_SURVEY, "tree,0,9,1e9,0"])},
        ["run"],
        "s.csv",
        "x_m = '1e9'",
    ),
    (
        "survey-one-row",
        {"s.yaml": with_survey(), "s.csv": survey(GOOD_SURVEY[:3])},
        ["run"],
        "s.csv",
        "at least two rows",
    ),
    (
        "survey-coincident",
        {"s.yaml": with_survey(), "s.csv": survey([*GOOD_SURVEY, "post,1,5,6,4"])},
        ["run"],
        "s.csv",
        "coincide",
    ),
    (
        "survey-duplicate-id",
        {"s.yaml": with_survey(), "s.csv": survey([*GOOD_SURVEY, "tree,1,0,4,4"])},
        ["run"],
        "s.csv",
        "tree 1,0: also on line",
    ),
    (
        "survey-kind",
        {"s.yaml": with_survey(), "s.csv": survey([*GOOD_SURVEY, "bush,0,0,1,1"])},
        ["run"],
        "s.csv",
        "kind = 'bush'",
    ),
    (
        "vector-map-missing",
        {"s.yaml": BASE + "nav:\n  vector_map_path: {d}/vm\n"},
        ["run"],
        "vm",
        "vector_map_path",
    ),
    (
        "prior-map-missing",
        {"s.yaml": BASE + "nav:\n  localizer: ndt\n  map_path: {d}/m.pcd\n"},
        ["run"],
        "m.pcd",
        "cannot read",
    ),
    (
        "pcd-no-points",
        {
            "s.yaml": BASE + "nav:\n  localizer: ndt\n  map_path: {d}/m.pcd\n",
            "m.pcd": "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            "WIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n",
        },
        ["run"],
        "m.pcd",
        "POINTS",
    ),
    (
        "pcd-short",
        {
            "s.yaml": BASE + "nav:\n  localizer: ndt\n  map_path: {d}/m.pcd\n",
            "m.pcd": "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            "WIDTH 100\nHEIGHT 1\nPOINTS 100\nDATA binary\n",
        },
        ["run"],
        "m.pcd",
        "m.pcd",
    ),
    (
        "pcd-garbage",
        {
            "s.yaml": BASE + "nav:\n  localizer: ndt\n  map_path: {d}/m.pcd\n",
            "m.pcd": b"\x89PNG\r\n\x1a\n" + bytes(64),
        },
        ["run"],
        "m.pcd",
        "m.pcd",
    ),
    (
        "pcd-ascii-text",
        {
            "s.yaml": BASE + "nav:\n  localizer: ndt\n  map_path: {d}/m.pcd\n",
            "m.pcd": "FIELDS x y z\nPOINTS 2\nDATA ascii\n1 2 3\n4 five 6\n",
        },
        ["run"],
        "m.pcd",
        "m.pcd",
    ),
    # --- the other commands' scenario and option checks
    ("world-bad", {"s.yaml": "orchard:\n  n_rowz: 3\n"}, ["world"], "s.yaml", "n_rowz"),
    ("map-bad", {"s.yaml": "robot:\n  speed_mps: fast\n"}, ["map"], "s.yaml", "speed_mps"),
    (
        "imu-cal-bad",
        {"s.yaml": "sensors:\n  imu: 3\n"},
        ["imu-calibration"],
        "s.yaml",
        "sensors.imu = 3",
    ),
    ("scenario-missing", {}, ["run", "{d}/none.yaml", "--out", "{d}/o"], "none.yaml", "none.yaml"),
    ("scenario-folder", {"f/x": "x"}, ["run", "{d}/f", "--out", "{d}/o"], "f", "Is a directory"),
    (
        "set-unknown",
        {"s.yaml": BASE},
        ["run", "{d}/s.yaml", "--out", "{d}/o", "--set", "robot.sped=1"],
        "override robot.sped",
        "no field 'sped'",
    ),
    (
        "set-bad-value",
        {"s.yaml": BASE},
        ["run", "{d}/s.yaml", "--out", "{d}/o", "--set", "robot.speed_mps=fast"],
        "s.yaml",
        "speed_mps = 'fast'",
    ),
    (
        "set-no-equals",
        {"s.yaml": BASE},
        ["run", "{d}/s.yaml", "--out", "{d}/o", "--set", "robot.speed_mps"],
        "--set",
        "PATH=VALUE",
    ),
    (
        "out-is-file",
        {"s.yaml": BASE, "o": "mine"},
        ["run", "{d}/s.yaml", "--out", "{d}/o"],
        "o",
        "not a folder",
    ),
    # --- sweeps
    (
        "sweep-unknown-key",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngird: {seed: [0]}\n"},
        ["sweep"],
        "w.yaml",
        "gird",
    ),
    (
        "sweep-base-missing",
        {"w.yaml": "base: nothere.yaml\ngrid: {seed: [0]}\n"},
        ["sweep"],
        "nothere.yaml",
        "nothere.yaml",
    ),
    (
        "sweep-bad-path",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {robot.sped: [1]}\n"},
        ["sweep"],
        "w.yaml",
        "robot.sped",
    ),
    (
        "sweep-bad-value",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {robot.speed_mps: [1.0, fast]}\n"},
        ["sweep"],
        "w.yaml",
        "fast",
    ),
    (
        "sweep-combination",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {sensors.lidar.columns: [1801]}\n"},
        ["sweep"],
        "w.yaml",
        "columns",
    ),
    (
        "sweep-empty-grid",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {seed: []}\n"},
        ["sweep"],
        "w.yaml",
        "non-empty list",
    ),
    ("sweep-not-utf8", {"w.yaml": b"base: \xff\n"}, ["sweep"], "w.yaml", "not UTF-8"),
    (
        "sweep-grid-scalar",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: 3\n"},
        ["sweep"],
        "w.yaml",
        "grid",
    ),
    (
        "sweep-workers",
        {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {seed: [0]}\n"},
        ["sweep", "{d}/w.yaml", "--out", "{d}/o", "--workers", "0"],
        "--workers",
        "--workers",
    ),
    # --- gates
    (
        "gate-bad-op",
        {"base.yaml": BASE, "g.yaml": gate(CRITERION.replace("'=='", "'~'"))},
        ["gate"],
        "g.yaml",
        "op",
    ),
    ("gate-no-criteria", {"base.yaml": BASE, "g.yaml": gate("")}, ["gate"], "g.yaml", "criteria"),
    (
        "gate-bound-nan",
        {"base.yaml": BASE, "g.yaml": gate(CRITERION.replace("bound: 0", "bound: .nan"))},
        ["gate"],
        "g.yaml",
        "bound",
    ),
    ("gate-scenario-missing", {"g.yaml": gate(CRITERION)}, ["gate"], "base.yaml", "base.yaml"),
    (
        "gate-criteria-scalar",
        {"base.yaml": BASE, "g.yaml": gate("criteria: 5\n")},
        ["gate"],
        "g.yaml",
        "criteria",
    ),
    (
        "gate-bad-set",
        {"base.yaml": BASE, "g.yaml": gate("set: {robot.sped: 1}\n" + CRITERION)},
        ["gate"],
        "g.yaml",
        "robot.sped",
    ),
    ("gate-not-utf8", {"g.yaml": b"name: \xfe\n"}, ["gate"], "g.yaml", "not UTF-8"),
    (
        "gate-unknown-metric",
        {"base.yaml": BASE, "g.yaml": gate(CRITERION.replace("collisions", "colisions"))},
        ["gate"],
        "g.yaml",
        "colisions",
    ),
    # --- replay and report
    ("replay-missing", {}, ["replay", "{d}/nobag", "--out", "{d}/o"], "nobag", "nobag"),
    (
        "replay-not-a-bag",
        {"bag/metadata.yaml": "rosbag2_bagfile_information: 7\n"},
        ["replay", "{d}/bag", "--out", "{d}/o"],
        "bag",
        "bag",
    ),
    (
        "replay-garbage-mcap",
        {"b.mcap": b"\x89MCAP0\r\n" + bytes(100)},
        ["replay", "{d}/b.mcap", "--out", "{d}/o"],
        "b.mcap",
        "b.mcap",
    ),
    (
        "replay-bad-param",
        {"b.mcap": b""},
        ["replay", "{d}/b.mcap", "--out", "{d}/o", "--param", "gnss_timeout_s"],
        "--param",
        "NAME=VALUE",
    ),
    ("report-not-results", {"r/thesis.txt": "mine"}, ["report", "{d}/r"], "r", "r"),
]

FILE_COMMANDS = {
    "run": lambda d, f: ["run", f"{d}/{f}", "--out", f"{d}/o"],
    "world": lambda d, f: ["world", f"{d}/{f}"],
    "map": lambda d, f: ["map", f"{d}/{f}", "--out", f"{d}/o"],
    "imu-calibration": lambda d, f: ["imu-calibration", f"{d}/{f}"],
    "sweep": lambda d, f: ["sweep", f"{d}/{f}", "--out", f"{d}/o"],
    "gate": lambda d, f: ["gate", f"{d}/{f}", "--out", f"{d}/o"],
}
"""A case whose command line is the command alone gets the file it is about and an --out."""


def test_the_corpus_covers_every_input_kind() -> None:
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)
    commands = {c[2][0] for c in CASES}
    assert commands >= {"run", "world", "map", "imu-calibration", "sweep", "gate", "replay"}


def listing(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes), and every folder (-> b'/')."""
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"/")
        for p in folder.rglob("*")
    }


def write_case(folder: Path, files: dict[str, str | bytes]) -> None:
    """Write a case's files into ``folder`` (``{d}`` in a text becomes the folder)."""
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content.replace("{d}", str(folder)))


def command_line(folder: Path, files: dict[str, str | bytes], args: list[str]) -> list[str]:
    """The case's arguments with ``{d}`` filled in, or the file command's full line."""
    if args[0] in FILE_COMMANDS and len(args) == 1:
        # The file the command is given: the sweep or gate, else the scenario.
        given = next((f for f in files if f in ("w.yaml", "g.yaml")), "s.yaml")
        return FILE_COMMANDS[args[0]](folder, given)
    return [a.replace("{d}", str(folder)) for a in args]


def invoke(
    args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> tuple[int, str, str]:
    """Run the console script's entry point in-process: exit status, stdout, stderr."""
    monkeypatch.setattr(sys, "argv", ["orchard-sim", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
    captured = capsys.readouterr()
    code = exit_info.value.code
    return (code if isinstance(code, int) else 1), captured.out, captured.err


@pytest.mark.parametrize(
    ("files", "args", "named", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    files: dict[str, str | bytes],
    args: list[str],
    named: str,
    fragment: str,
) -> None:
    write_case(tmp_path, files)
    before = listing(tmp_path)
    code, out, err = invoke(command_line(tmp_path, files, args), capsys, monkeypatch)
    assert code == 2, (out[-500:], err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("orchard-sim: error: "), line
    assert "Traceback" not in out + err
    assert named in line and fragment in line, line
    assert not re.search(r"(\S+): \1:", line), line  # the file named once, not twice over
    # A value is echoed shortened (the registry's list of parameter names is the longest).
    assert len(line) < 1000, line
    assert listing(tmp_path) == before


def test_a_bad_sweep_grid_value_is_found_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The sweep validates every run up front: the good first value must not have run.
    write_case(
        tmp_path, {"base.yaml": BASE, "w.yaml": "base: base.yaml\ngrid: {orchard.n_rows: [3, 0]}\n"}
    )
    code, _, err = invoke(
        ["sweep", str(tmp_path / "w.yaml"), "--out", str(tmp_path / "o")], capsys, monkeypatch
    )
    assert code == 2 and "n_rows = 0" in err and not (tmp_path / "o").exists()


def test_a_vector_map_without_the_routes_alley_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from orchard_sim.config import OrchardConfig
    from orchard_sim.seeding import world_rng
    from orchard_sim.world import make_layout
    from orchard_sim.world.survey import surveyed_vector_map

    # A map of a two-row orchard (one alley, 0) for a route over alleys 1 and 0.
    layout = make_layout(OrchardConfig(n_rows=2, trees_per_row=5), world_rng(0))
    surveyed_vector_map(layout, 0.0, world_rng(1)).save(tmp_path / "vm")
    write_case(tmp_path, {"s.yaml": BASE + "nav:\n  vector_map_path: {d}/vm\n"})
    before = listing(tmp_path)
    code, _, err = invoke(command_line(tmp_path, {"s.yaml": ""}, ["run"]), capsys, monkeypatch)
    assert code == 2, err
    assert err.strip().splitlines() == [
        f"orchard-sim: error: {tmp_path}/s.yaml: route.alleys: alley 1 is not in "
        f"nav.vector_map_path: {tmp_path}/vm (its alleys: 0)"
    ]
    assert listing(tmp_path) == before
