"""ROS 2 bags: a run written as rosbag2 (MCAP), read back by rosbags and mcap, and replayed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from typer.testing import CliRunner

from nav_stack.messages import (
    CameraFrame,
    CameraIntrinsics,
    Extrinsics,
    FixQuality,
    GnssFix,
    ImuSample,
    LidarScan,
)
from orchard_sim.bag import cdr, ros
from orchard_sim.bag.replay import BagError, load_robot_file, replay
from orchard_sim.bag.writer import BagRecorder
from orchard_sim.cli import app
from orchard_sim.config import BagTopicsConfig, Scenario
from orchard_sim.harness.prior_map import cached_map
from orchard_sim.harness.run import simulate

runner = CliRunner()

SENSOR_COUNTS = {  # topic -> the sensor whose messages it carries
    "/imu/data": "imu",
    "/imu/mag": "imu",
    "/gnss/fix": "gnss",
    "/gnss/nmea_sentence": "gnss",
    "/points_raw": "lidar",
    "/wheel/joint_states": "wheel_odometry",
}


def scenario(localizer: str, **bag: object) -> Scenario:
    return Scenario.model_validate(
        {
            "seed": 1,
            "orchard": {"n_rows": 3, "trees_per_row": 8},
            "route": {"alleys": [0]},
            "nav": {"localizer": localizer},
            "sim": {"max_duration_s": 20.0, "stamps_in_whole_ns": True},
            "realism": {"profile": "field"},
            "bag": bag,
        }
    )


def record(cfg: Scenario, folder: Path):
    with BagRecorder(folder, cfg.bag) as recorder:
        result = simulate(cfg, recorder)
    return result, recorder


@pytest.fixture(scope="module")
def ekf_bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bags") / "ekf"
    cfg = scenario("gnss_ins_ekf")
    result, recorder = record(cfg, folder)
    return cfg, result, recorder, folder


def read_all(folder: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([folder]) as reader:
        for connection, log_ns, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((log_ns, message))
    return out


def test_the_bag_is_a_rosbag2_folder_of_one_mcap_file_and_nothing_is_left_beside_it(
    ekf_bag,
) -> None:
    _, _, _, folder = ekf_bag
    assert sorted(p.name for p in folder.iterdir()) == ["ekf.mcap", "metadata.yaml"]
    assert sorted(p.name for p in folder.parent.iterdir()) == ["ekf"]  # no staging left
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    assert "orchard_sim.robot" in info["custom_data"]


def test_every_topic_holds_every_message_of_its_sensor_with_monotonic_stamps(ekf_bag) -> None:
    _, result, recorder, folder = ekf_bag
    messages = read_all(folder)
    readings = result.sensor_log.readings
    for topic, sensor in SENSOR_COUNTS.items():
        assert len(messages[topic]) == len(readings[sensor]), topic
        stamps = [ros.seconds(m.header.stamp) for _, m in messages[topic]]
        assert stamps == [r.stamp_s for r in readings[sensor]], topic  # whole ns: bit for bit
        assert np.all(np.diff(stamps) > 0), topic
    # One per control period: the truth has one more sample (the start) unless the run ended
    # on the path's end, before stepping.
    control_periods = len(messages["/clock"])
    assert len(result.truth) - 1 <= control_periods <= len(result.truth)
    for topic in ("/ground_truth/odom", "/tf"):
        assert len(messages[topic]) == control_periods, topic
    assert len(messages["/localization/odom"]) == len(result.estimate)
    assert len(messages["/plan"]) == 1 and len(messages["/tf_static"]) == 1
    assert recorder.messages == {topic: len(m) for topic, m in messages.items()}
    log_ns = sorted(t for rows in messages.values() for t, _ in rows)
    assert len(set(log_ns)) == len(log_ns)  # log times strictly increasing: replay's order


def test_the_mcap_reader_sees_the_same_topics_counts_and_schemas(ekf_bag) -> None:
    _, _, recorder, folder = ekf_bag
    with (folder / "ekf.mcap").open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        counts = {
            channel.topic: summary.statistics.channel_message_counts[cid]
            for cid, channel in summary.channels.items()
        }
        schemas = {
            channel.topic: summary.schemas[channel.schema_id].name
            for channel in summary.channels.values()
        }
        assert all(ch.message_encoding == "cdr" for ch in summary.channels.values())
        first_log_ns = [message.log_time for _, _, message in reader.iter_messages()]
    assert counts == recorder.messages
    assert schemas["/points_raw"] == "sensor_msgs/msg/PointCloud2"
    assert schemas["/gnss/fix"] == "sensor_msgs/msg/NavSatFix"
    assert schemas["/gnss/nmea_sentence"] == "nmea_msgs/msg/Sentence"
    assert schemas["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert first_log_ns == sorted(first_log_ns)


def test_tf_static_holds_the_believed_mounts_and_the_true_ones_apart(ekf_bag) -> None:
    _, result, _, folder = ekf_bag
    ((_, tf_static),) = read_all(folder)["/tf_static"]
    tree = {
        (t.header.frame_id, t.child_frame_id): ros.extrinsics_of(t) for t in tf_static.transforms
    }
    assert ("map", "odom") in tree
    context = result.nav.context
    believed = {
        "imu_link": context.imu,
        "gnss_link": context.gnss_antenna,
        "lidar_link": result.sensor_log.readings["lidar"][0].extrinsics,
    }
    for frame, extrinsics in believed.items():
        got = tree[("base_link", frame)]
        assert np.array_equal(got.translation_m, extrinsics.translation_m), frame
        assert np.array_equal(got.quat_wxyz, extrinsics.quat_wxyz), frame
    assert {c for p, c in tree if p == "ground_truth/base_link"} == {
        "ground_truth/imu_link",
        "ground_truth/gnss_link",
        "ground_truth/lidar_link",
    }
    # Field realism: each belief is off the truth by a hand calibration's residual (~1 cm).
    for frame in believed:
        true = tree[("ground_truth/base_link", "ground_truth/" + frame)]
        offset = np.linalg.norm(tree[("base_link", frame)].translation_m - true.translation_m)
        assert 0.0 < offset < 0.05, frame


def test_point_clouds_have_the_velodyne_fields_and_every_point(ekf_bag) -> None:
    _, result, _, folder = ekf_bag
    clouds = [m for _, m in read_all(folder)["/points_raw"]]
    scans = result.sensor_log.readings["lidar"]
    names = [f.name for f in clouds[0].fields]
    assert names == ["x", "y", "z", "intensity", "ring", "time"]  # field LiDAR: intensity
    assert clouds[0].header.frame_id == "lidar_link" and clouds[0].height == 1
    for cloud, scan in zip(clouds, scans, strict=True):
        assert cloud.width == len(scan.points_m)
        back = ros.lidar_scan(cloud, scan.sweep_duration_s, scan.extrinsics)
        np.testing.assert_allclose(back.points_m, scan.points_m, atol=2e-6)  # float32
        np.testing.assert_array_equal(back.ring, scan.ring)
        np.testing.assert_array_equal(back.intensity, scan.intensity)
        np.testing.assert_allclose(back.time_offset_s, scan.time_offset_s, atol=1e-8)


def test_fixes_carry_the_ros_status_the_sd_and_a_gga_with_the_quality(ekf_bag) -> None:
    _, result, _, folder = ekf_bag
    messages = read_all(folder)
    fixes = result.sensor_log.readings["gnss"]
    status = {FixQuality.RTK_FIXED: 2, FixQuality.RTK_FLOAT: 2, FixQuality.DGPS: 1}
    for (_, navsat), (_, gga), fix in zip(
        messages["/gnss/fix"], messages["/gnss/nmea_sentence"], fixes, strict=True
    ):
        assert navsat.status.status == status.get(fix.quality, 0 if fix.quality else -1)
        assert navsat.position_covariance_type == 2
        np.testing.assert_array_equal(
            np.sqrt(navsat.position_covariance[[0, 4, 8]]), fix.sigma_enu_m
        )
        assert ros.parse_gga(gga.sentence) == (fix.quality, fix.satellites_used)
        back = ros.gnss_fix(navsat, ros.parse_gga(gga.sentence))
        np.testing.assert_array_equal(  # NaN where the receiver has no fix
            [back.latitude_deg, back.longitude_deg, back.height_m],
            [fix.latitude_deg, fix.longitude_deg, fix.height_m],
        )
        assert "nan" not in gga.sentence
    assert {f.quality for f in fixes} >= {FixQuality.RTK_FIXED}


def test_a_gga_sentence_is_valid_nmea() -> None:
    fix = GnssFix(3723.5, -34.25, 150.5, 30.0, FixQuality.RTK_FLOAT, 14, np.array([0.1, 0.2, 0.3]))
    sentence = ros.gga_sentence(fix)
    body = sentence[1 : sentence.index("*")]
    checksum = 0
    for char in body:
        checksum ^= ord(char)
    assert sentence.endswith(f"*{checksum:02X}")
    fields = body.split(",")
    assert fields[0] == "GPGGA" and fields[1] == "010203.50"
    assert fields[2].startswith("3415.0000") and fields[3] == "S"
    assert fields[4].startswith("15030.0000") and fields[5] == "E"
    assert fields[6:8] == ["5", "14"]
    with pytest.raises(ros.RosConversionError, match="checksum"):
        ros.parse_gga(sentence[:-2] + "00")


def test_camera_frames_round_trip_as_image_and_camera_info() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    intrinsics = CameraIntrinsics(64, 48, 50.5, 51.5, 31.75, 23.25, (0.1, -0.02, 0.001, 0.002, 0.0))
    mount = Extrinsics(np.array([0.3, 0.1, 0.5]), np.array([0.5, -0.5, 0.5, -0.5]))
    frame = CameraFrame(12.5, image, intrinsics, mount)
    msg, info = ros.camera_messages(frame, "camera_optical_frame")
    assert msg.encoding == "rgb8" and msg.step == 64 * 3 and info.distortion_model == "plumb_bob"
    raw_msg = ros.TYPESTORE.serialize_cdr(msg, msg.__msgtype__)
    raw_info = ros.TYPESTORE.serialize_cdr(info, info.__msgtype__)
    back = ros.camera_frame(
        ros.TYPESTORE.deserialize_cdr(raw_msg, msg.__msgtype__),
        ros.TYPESTORE.deserialize_cdr(raw_info, info.__msgtype__),
        mount,
    )
    assert back.intrinsics == intrinsics and back.stamp_s == 12.5
    np.testing.assert_array_equal(back.image_rgb, image)


def test_float64_points_are_exact_and_float32_points_within_a_micrometre() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-60, 60, (500, 3))
    scan = LidarScan(
        1.25,
        0.1,
        points,
        np.linalg.norm(points, axis=1),
        rng.integers(0, 16, 500),
        np.arctan2(points[:, 1], points[:, 0]),
        np.sort(rng.uniform(0, 0.1, 500)),
        Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
    )
    for point_type, tolerance in (("float64", 0.0), ("float32", 4e-6)):
        cloud = ros.point_cloud(scan, "lidar_link", point_type)
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "ring", "time"]  # no intensity
        assert cloud.point_step % 4 == 0
        back = ros.lidar_scan(cloud, 0.1, scan.extrinsics)
        assert np.abs(back.points_m - points).max() <= tolerance
        np.testing.assert_array_equal(back.ring, scan.ring)


def test_replay_gives_the_run_s_estimate_through_the_ekf(ekf_bag) -> None:
    _, result, _, folder = ekf_bag
    replayed = replay(folder, "gnss_ins_ekf")
    run = result.estimate
    assert len(replayed.estimate) == len(run) > 100
    assert np.array_equal(replayed.estimate.time_s, run.time_s)
    assert np.abs(replayed.estimate.position_m - run.position_m).max() <= 1e-9
    assert np.abs(replayed.estimate.quat_wxyz - run.quat_wxyz).max() <= 1e-9
    for name in ("loc_ate_rmse", "loc_lateral_mean", "loc_heading_mean"):
        assert replayed.metrics[name].value == pytest.approx(result.metrics[name].value, abs=1e-9)
    assert replayed.metrics["loc_rtk_horizontal_rmse"].value < 0.05  # RTK as the reference


def test_a_bag_without_clock_is_estimated_at_the_given_rate(ekf_bag) -> None:
    _, result, _, folder = ekf_bag
    topics = BagTopicsConfig(clock="/not_recorded")
    replayed = replay(folder, "gnss_ins_ekf", topics=topics, rate_hz=50.0)
    assert len(replayed.modes) == pytest.approx(len(result.truth), abs=2)
    # Estimates at other instants (ticks of log time, not the run's periods): the same error
    # against the truth interpolated at their stamps, to a millimetre. (loc_ate_rmse, evo's
    # nearest-stamp association, moves with the estimates' phase against the truth samples.)
    assert replayed.metrics["loc_ate_horizontal_rmse"].value == pytest.approx(
        result.metrics["loc_ate_horizontal_rmse"].value, abs=0.001
    )


def test_replay_runs_ndt_on_the_run_s_bag_bit_for_bit(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ORCHARD_SIM_CACHE", str(tmp_path / "maps"))
    cfg = scenario("ndt", point_type="float64")
    result, _ = record(cfg, tmp_path / "ndt")
    map_path, built = cached_map(cfg)
    assert not built  # the run built it
    replayed = replay(tmp_path / "ndt", "ndt", {"map_path": str(map_path)})
    assert np.sum(result.estimate.mode == "lidar") > 200  # NDT matched the scans (4 s +)
    assert len(replayed.estimate) == len(result.estimate)
    assert np.abs(replayed.estimate.position_m - result.estimate.position_m).max() <= 1e-9
    assert list(replayed.estimate.mode) == list(result.estimate.mode)


# -- bad bags --------------------------------------------------------------------------------


def test_a_missing_topic_an_unknown_type_and_no_robot_description_are_one_line_errors(
    ekf_bag, tmp_path
) -> None:
    _, _, _, folder = ekf_bag
    with pytest.raises(
        BagError, match=r"topic /velodyne_points \(sensor_msgs/msg/PointCloud2\) is missing"
    ):
        replay(folder, "kiss_icp_ins", topics=BagTopicsConfig(lidar="/velodyne_points"))
    odd = tmp_path / "odd"
    store = ros.TYPESTORE
    with Writer(odd, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection("/imu/data", "std_msgs/msg/String", typestore=store)
        text = store.types["std_msgs/msg/String"](data="hello")
        writer.write(connection, 1, store.serialize_cdr(text, "std_msgs/msg/String"))
    with pytest.raises(BagError, match=r"topic /imu/data: message type 'std_msgs/msg/String'"):
        replay(odd, "ins_only")
    bare = tmp_path / "bare"
    with Writer(bare, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=store)
        connection = writer.add_connection(
            "/imu/mag", "sensor_msgs/msg/MagneticField", typestore=store
        )
    with pytest.raises(BagError, match=r"no orchard_sim\.robot metadata.*--robot FILE"):
        replay(bare, "ins_only")
    robot = tmp_path / "robot.yaml"
    robot.write_text(
        "geodetic_origin: [34.3, 108.0, 450.0]\n"
        "magnetic_field_enu_t: [0, 2e-5, -4e-5]\n"
        "max_speed_mps: -1\n"
    )
    with pytest.raises(
        BagError, match=r"robot.yaml: max_speed_mps = -1: Input should be greater than 0"
    ):
        replay(bare, "ins_only", robot_file=robot)


def test_a_truncated_bag_exits_2_naming_where_it_ends(ekf_bag, tmp_path) -> None:
    _, _, _, folder = ekf_bag
    cut = tmp_path / "ekf"
    cut.mkdir()
    (cut / "metadata.yaml").write_text((folder / "metadata.yaml").read_text())
    data = (folder / "ekf.mcap").read_bytes()
    (cut / "ekf.mcap").write_bytes(data[: len(data) // 2])
    result = runner.invoke(app, ["replay", str(cut), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and f"ends at byte {len(data) // 2}" in lines[0], result.output
    assert not (tmp_path / "r").exists()


def test_the_cli_replays_a_bag_and_writes_estimate_truth_and_metrics(ekf_bag, tmp_path) -> None:
    _, result, _, folder = ekf_bag
    out = tmp_path / "replay"
    invoked = runner.invoke(
        app, ["replay", str(folder), "--out", str(out), "--nav", "gnss_ins_ekf"]
    )
    assert invoked.exit_code == 0, invoked.output
    assert sorted(p.name for p in out.iterdir()) == [
        "estimate.tum",
        "metrics.json",
        "replay.yaml",
        "truth.tum",
    ]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["loc_ate_rmse"]["value"] == pytest.approx(
        result.metrics["loc_ate_rmse"].value, abs=1e-9
    )
    for args, message in (
        (["--nav", "ndt"], "needs a prior map"),
        (["--nav", "oracle"], "fed ground truth"),
        (["--topic", "lidar=points"], "--topic lidar = 'points'"),
        (["--param", "nope=1"], "no parameter 'nope'"),
    ):
        bad = runner.invoke(app, ["replay", str(folder), "--out", str(tmp_path / "x"), *args])
        assert bad.exit_code == 2, (args, bad.output)
        assert len(bad.output.strip().splitlines()) == 1 and message in bad.output, bad.output


def test_run_bag_writes_the_bag_and_refuses_a_user_folder(tmp_path) -> None:
    scenario_file = tmp_path / "s.yaml"
    scenario_file.write_text(
        "orchard: {n_rows: 3, trees_per_row: 4}\nroute: {alleys: [0]}\nsim: {max_duration_s: 5}\n"
    )
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.txt").write_text("keep me")
    refused = runner.invoke(
        app, ["run", str(scenario_file), "--out", str(tmp_path / "r"), "--bag", str(mine)]
    )
    assert refused.exit_code == 2 and "thesis.txt" in refused.output
    assert (mine / "thesis.txt").read_text() == "keep me"
    inside = runner.invoke(
        app,
        [
            "run",
            str(scenario_file),
            "--out",
            str(tmp_path / "r"),
            "--bag",
            str(tmp_path / "r" / "b"),
        ],
    )
    assert inside.exit_code == 2 and "inside --out" in inside.output
    ok = runner.invoke(
        app, ["run", str(scenario_file), "--out", str(tmp_path / "r"), "--bag", str(tmp_path / "b")]
    )
    assert ok.exit_code == 0, ok.output
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["b.mcap", "metadata.yaml"]
    again = runner.invoke(
        app, ["run", str(scenario_file), "--out", str(tmp_path / "r"), "--bag", str(tmp_path / "b")]
    )
    assert again.exit_code == 0, again.output  # an earlier bag of ours is replaced
    assert sorted(os.listdir(tmp_path)) == ["b", "mine", "r", "s.yaml"]


def test_the_packed_messages_are_the_bytes_rosbags_serialises() -> None:
    rng = np.random.default_rng(3)
    sample = ImuSample(12.345678901, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    imu, magnetic = ros.imu_messages(sample, "imu_link")
    packed_imu, packed_magnetic = cdr.imu(sample, "imu_link")
    serialise = ros.TYPESTORE.serialize_cdr
    assert packed_imu == bytes(serialise(imu, imu.__msgtype__))
    assert packed_magnetic == bytes(serialise(magnetic, magnetic.__msgtype__))
    clock = ros.T["rosgraph_msgs/msg/Clock"](clock=ros.ros_time(7.02))
    assert cdr.clock(7.02) == bytes(serialise(clock, clock.__msgtype__))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    position, velocity, omega = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    covariance = rng.normal(size=(6, 6))
    for child, angular, cov in (
        ("ground_truth/base_link", omega, None),
        ("base_link", None, covariance),
    ):
        message = ros.odometry(3.5, child, position, q, velocity, angular, cov)
        packed = cdr.odometry(3.5, child, position, q, velocity, angular, cov)
        assert packed == bytes(serialise(message, message.__msgtype__)), child
    poses = [
        (1.25, "map", "ground_truth/base_link", Extrinsics(position, q)),
        (1.23456789, "odom", "base_link", Extrinsics(velocity, q[::-1] / np.linalg.norm(q))),
    ]
    for transforms in (poses[:1], poses):
        message = ros.T["tf2_msgs/msg/TFMessage"](
            transforms=[ros.transform(t, p, c, e) for t, p, c, e in transforms]
        )
        assert cdr.tf_message(transforms) == bytes(serialise(message, message.__msgtype__))


def test_a_sqlite3_bag_replays_as_its_mcap_twin(ekf_bag, tmp_path) -> None:
    _, result, _, folder = ekf_bag
    twin = tmp_path / "sqlite"
    with AnyReader([folder]) as reader, Writer(twin, version=9) as writer:  # sqlite3 storage
        for key, value in reader.readers[0].storage.metadata.custom.items():
            writer.set_custom_data(key, value)
        out = {}
        for connection in reader.connections:
            out[connection.id] = writer.add_connection(
                connection.topic, connection.msgtype, typestore=ros.TYPESTORE
            )
        for connection, log_ns, raw in reader.messages():
            writer.write(out[connection.id], log_ns, raw)
    assert any(p.suffix == ".db3" for p in twin.iterdir())
    replayed = replay(twin, "gnss_ins_ekf")
    assert np.array_equal(replayed.estimate.position_m, result.estimate.position_m)


def test_a_robot_file_is_read_as_strictly_as_a_scenario(tmp_path) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text("geodetic_origin: &o [34.3, 108.0, 450.0]\nmagnetic_field_enu_t: *o\n")
    with pytest.raises(BagError, match=r"robot\.yaml:2: aliases \(\*name\) are not allowed"):
        load_robot_file(robot)
    robot.write_bytes(b"geodetic_origin: [34.3, 108.0, 450.0]\nname: \xff\n")
    with pytest.raises(BagError, match=r"robot\.yaml: the robot description is not UTF-8"):
        load_robot_file(robot)
