"""Recordings read back by readers nobody here wrote: PyPI's `mcap` with its protobuf and ROS 2
decoders, and Rerun's command line; the live server through a plain WebSocket client."""

import csv
import json
import os
import pathlib
import shutil
import signal
import struct
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

import armsight

mcap_reader = pytest.importorskip("mcap.reader")
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap.records import Message  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders  # noqa: E402
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders  # noqa: E402

SECONDS = "1.5"
CAMERAS = ("camera1", "camera2")
JOINTS = ("joint1", "joint2", "joint3", "joint4")

FOXGLOVE_CHANNELS = {
    "/camera1/image": "foxglove.CompressedImage",
    "/camera2/image": "foxglove.CompressedImage",
    "/camera1/calibration": "foxglove.CameraCalibration",
    "/camera2/calibration": "foxglove.CameraCalibration",
    "/camera1/annotations": "foxglove.ImageAnnotations",
    "/camera2/annotations": "foxglove.ImageAnnotations",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/joints": "armsight.Joints",
    "/tracking": "armsight.Tracking",
}

ROS2_CHANNELS = {
    "/camera1/robot/image_raw": "sensor_msgs/msg/Image",
    "/camera2/robot/image_raw": "sensor_msgs/msg/Image",
    "/camera1/robot/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera2/robot/camera_info": "sensor_msgs/msg/CameraInfo",
    "/robot/joint_states": "sensor_msgs/msg/JointState",
    "/robot/joint_estimates": "sensor_msgs/msg/JointState",
    "/tf": "tf2_msgs/msg/TFMessage",
    **{f"/robot/{j}_position_controller/command": "std_msgs/msg/Float64" for j in JOINTS},
}


class JsonDecoders:
    """JSON messages decoded as JSON (the `mcap` package has no factory of its own for them)."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def run_recorded(cli, tmp: pathlib.Path, scenario: str, *flags: str) -> pathlib.Path:
    """`armsight run` with a recording and every frame saved; returns the output folder."""
    out = tmp / "out"
    subprocess.run(
        [str(cli), "run", scenario, "--duration", SECONDS, "--out", str(out), "--quiet",
         "--save-frames", "1", "--mcap", str(tmp / "run.mcap"), *flags],
        check=True, capture_output=True, timeout=300,
    )
    return out


def csv_rows(out: pathlib.Path) -> list:
    with open(out / "timeseries.csv", newline="") as f:
        return list(csv.DictReader(f))


def messages(path: pathlib.Path, decoders) -> dict:
    """Every message by topic: (schema name, log time, decoded), in log time order."""
    by_topic = {}
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[decoders, JsonDecoders()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            by_topic.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return by_topic


def frame_png(out: pathlib.Path, camera: str, frame: int) -> np.ndarray:
    """A saved frame as RGB."""
    image = cv2.imread(str(out / "frames" / f"{camera}_{frame:06d}.png"), cv2.IMREAD_COLOR)
    assert image is not None
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def saved_frames(out: pathlib.Path, camera: str) -> list:
    return sorted(int(p.stem.split("_")[1]) for p in (out / "frames").glob(f"{camera}_*.png"))


def test_foxglove_profile_reads_back_whole(cli, tmp_path):
    out = run_recorded(cli, tmp_path, "vision1")
    rows = csv_rows(out)
    times_ns = [round(float(r["time"]) * 1e9) for r in rows]
    got = messages(tmp_path / "run.mcap", ProtobufDecoders())
    # Protobuf channels decode through the protobuf factory; JSON ones come back raw.
    assert {t: m[0][0] for t, m in got.items()} == FOXGLOVE_CHANNELS
    for topic, found in got.items():
        assert [t for _, t, _ in found] == times_ns, f"{topic}: one message per frame pair"
    # The joints, as the CSV has them (it prints 9 decimals).
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f)
        joints = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/joints"])]
    assert len(joints) == len(rows)
    for row, message in zip(rows, joints):
        assert message["name"] == list(JOINTS)
        for i, joint in enumerate(JOINTS):
            assert abs(message["truth"][i] - float(row[f"{joint}_true"])) < 1e-9
            assert abs(message["command"][i] - float(row[f"{joint}_cmd"])) < 1e-9
            est = row[f"{joint}_est"]
            if est and message["estimate"][i] is not None:
                assert abs(message["estimate"][i] - float(est)) < 1e-9
                assert abs(message["error"][i] - (float(est) - float(row[f"{joint}_true"]))) < 2e-9
    assert sum(m["estimate"][1] is not None for m in joints) >= len(rows) - 3
    # Each image equals the frame saved as PNG, pixel for pixel.
    for camera in CAMERAS:
        frames = saved_frames(out, camera)
        images = got[f"/{camera}/image"]
        assert len(images) == len(frames)
        for frame, (_, _, image) in list(zip(frames, images))[::9]:
            assert image.format == "png" and image.frame_id == camera
            decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR),
                                   cv2.COLOR_BGR2RGB)
            assert np.array_equal(decoded, frame_png(out, camera, frame))
    # The calibration is the Sim's.
    with armsight.Sim("vision1") as sim:
        cameras = {c["name"]: c for c in sim.cameras()}
    for camera in CAMERAS:
        info = got[f"/{camera}/calibration"][0][2]
        assert np.allclose(np.reshape(info.K, (3, 3)), cameras[camera]["K"])
        assert (info.width, info.height) == (800, 800)
    # Two trees of transforms: true and estimated, with the cameras.
    children = {t.child_frame_id for t in got["/tf"][len(rows) // 2][2].transforms}
    assert {"camera1", "camera2", "estimate/link2", "link2"} <= children
    # The robot, the scenario and the summary ride along.
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f)
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(attachments) == {"robot.ron", "scenario.ron", "summary.json"}
    summary = json.loads(attachments["summary.json"].data)
    assert summary == json.loads((out / "summary.json").read_text())
    assert metadata["armsight"]["scenario"] == "vision1"


def test_ros2_profile_decodes_with_ros2s_own_decoder(cli, tmp_path):
    out = run_recorded(cli, tmp_path, "vision1", "--mcap-profile", "ros2", "--mcap-images-every", "2")
    rows = csv_rows(out)
    got = messages(tmp_path / "run.mcap", Ros2Decoders())
    assert {t: m[0][0] for t, m in got.items()} == ROS2_CHANNELS
    times_ns = [round(float(r["time"]) * 1e9) for r in rows]
    estimated_ns = [t for t, r in zip(times_ns, rows) if r["joint2_est"]]
    for topic, found in got.items():
        if topic.endswith("image_raw"):
            continue
        # The estimate is published for the frame pairs that have one.
        want = estimated_ns if topic == "/robot/joint_estimates" else times_ns
        assert [t for _, t, _ in found] == want, topic
    for row, (_, _, state) in zip(rows, got["/robot/joint_states"]):
        assert list(state.name) == list(JOINTS)
        assert np.allclose(state.position, [float(row[f"{j}_true"]) for j in JOINTS], atol=1e-9)
        assert state.header.stamp.sec * 10**9 + state.header.stamp.nanosec == round(float(row["time"]) * 1e9)
    # Images of every other frame pair, equal to the saved frames.
    for camera in CAMERAS:
        frames = saved_frames(out, camera)
        images = got[f"/{camera}/robot/image_raw"]
        assert len(images) == len([f for f in frames if f % 2 == 0])
        for frame, (_, _, image) in list(zip([f for f in frames if f % 2 == 0], images))[::5]:
            assert (image.encoding, image.height, image.width, image.step) == ("rgb8", 800, 800, 2400)
            pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(800, 800, 3)
            assert np.array_equal(pixels, frame_png(out, camera, frame))
        info = got[f"/{camera}/robot/camera_info"][0][2]
        assert info.distortion_model == "plumb_bob" and len(info.k) == 9 and len(info.p) == 12
    commands = got["/robot/joint2_position_controller/command"]
    assert np.allclose([c.data for _, _, c in commands], [float(r["joint2_cmd"]) for r in rows], atol=1e-9)
    tf = got["/tf"][len(rows) // 2][2].transforms
    assert {t.child_frame_id for t in tf} >= {"link1", "link2", "estimate/link2", "camera1"}


def test_sim_records_and_the_recording_matches_its_truth(tmp_path):
    path = tmp_path / "sim.mcap"
    truths = {}
    with armsight.Sim("vision2") as sim:
        sim.record(path)
        assert sim.recording
        for _ in range(12):
            sim.step_frame()
            truths[round(sim.frame_time * 1e9)] = sim.truth(sim.frame_time)["angles"]
        assert sim.stop_recording() == str(path)
        assert not sim.recording
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        joints = {m.log_time: json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/joints"])}
        images = sum(1 for _ in reader.iter_messages(topics=["/camera1/image"]))
    assert set(truths) <= set(joints)
    for t, truth in truths.items():
        assert np.allclose(joints[t]["truth"], truth, atol=1e-12)
    assert images >= 12


def test_bad_recordings_are_refused(cli, tmp_path):
    with armsight.Sim("vision1", capture=False) as sim:
        with pytest.raises(ValueError, match="profile"):
            sim.record(tmp_path / "a.mcap", profile="ros1")
        with pytest.raises(ValueError, match="images_every"):
            sim.record(tmp_path / "a.mcap", images_every=0)
        with pytest.raises(ValueError, match="path, a live address"):
            sim.record()
        with pytest.raises(OSError, match="no-such-dir"):
            sim.record(tmp_path / "no-such-dir" / "a.mcap")
    for flags, message in [
        (["--mcap", str(tmp_path / "b.mcap"), "--mcap-profile", "ros1"], "unknown recording profile"),
        (["--mcap", str(tmp_path / "b.mcap"), "--mcap-images-every", "0"], "at least 1"),
        (["--foxglove", "nowhere"], "host:port"),
        (["--mcap-profile", "ros2"], "give --mcap FILE too"),
        (["--mcap-images-every", "5"], "give --mcap FILE or --foxglove"),
    ]:
        done = subprocess.run([str(cli), "run", "vision1", "--duration", "1", "--out",
                               str(tmp_path / "o"), "--quiet", *flags],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode != 0
        assert message in done.stderr and done.stderr.count("\n") == 1, done.stderr
        assert not (tmp_path / "o").exists()


def test_a_killed_run_leaves_a_recording_readable_to_its_last_chunk(cli, tmp_path):
    path = tmp_path / "killed.mcap"
    run = subprocess.Popen([str(cli), "run", "vision1", "--duration", "60", "--out",
                            str(tmp_path / "o"), "--quiet", "--mcap", str(path)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and (not path.exists() or path.stat().st_size < 3_000_000):
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        run.send_signal(signal.SIGKILL)
        run.wait()
    assert path.stat().st_size >= 3_000_000
    # No footer: a reader that streams the records reads every whole chunk, then finds the end.
    joints, last = [], None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Message):
                    last = record.log_time
        except Exception as e:  # the cut-off record at the end
            ended = e
        else:
            ended = None
    with open(path, "rb") as f:
        decoded = 0
        try:
            for _, channel, message, _ in mcap_reader.NonSeekingReader(
                    f, decoder_factories=[ProtobufDecoders(), JsonDecoders()]).iter_decoded_messages(
                    log_time_order=False):
                decoded += 1
                if channel.topic == "/joints":
                    joints.append(json.loads(message.data)["time"])
        except Exception as e:  # the chunk in progress: its length is still a placeholder
            assert "CHUNK record has length" in str(e), e
    assert last is not None and last >= 1e9, "at least a sim second recorded before the kill"
    assert decoded > 100
    assert joints == sorted(joints) and joints[-1] >= 1.0
    print(f"killed run: {len(joints)} frame pairs readable, up to {joints[-1]:.2f} s; end: {ended!r}")


def rerun_command():
    """Rerun's command line: beside this Python (a venv's), else on PATH."""
    beside = pathlib.Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    if found is None:
        if os.environ.get("ARMSIGHT_NEED_RERUN"):
            pytest.fail("rerun-sdk is not installed: pip install './python[test,rerun]'")
        pytest.skip("rerun-sdk not installed (pip install './python[rerun]')")
    subprocess.run([found, "analytics", "disable"], capture_output=True, timeout=60)
    return found


def test_rerun_finds_no_issue_and_converts_cameras_calibration_and_transforms(cli, tmp_path):
    rerun = rerun_command()
    run_recorded(cli, tmp_path, "vision1")
    path = tmp_path / "run.mcap"
    check = subprocess.run([rerun, "mcap", "check", str(path)], capture_output=True, text=True, timeout=300)
    print(check.stdout, check.stderr)
    assert check.returncode == 0, check.stdout + check.stderr
    statuses = {line.split()[3]: line.split()[0] for line in check.stdout.splitlines()
                if len(line.split()) >= 5 and line.split()[3] in FOXGLOVE_CHANNELS}
    assert statuses == {topic: "ok" for topic in FOXGLOVE_CHANNELS}, check.stdout
    rrd = tmp_path / "run.rrd"
    subprocess.run([rerun, "mcap", "convert", str(path), "-o", str(rrd)], check=True,
                   capture_output=True, timeout=300)
    printed = subprocess.run([rerun, "rrd", "print", str(rrd)],
                             capture_output=True, text=True, timeout=300)
    text = printed.stdout + printed.stderr
    for camera in CAMERAS:
        assert f"/{camera}/image" in text
        assert f"/{camera}/calibration" in text
    for needed in ("EncodedImage", "Pinhole", "Transform3D"):
        assert needed in text, f"{needed} not in rerun's conversion"


def test_the_windows_recording_reads_back(cli, tmp_path):
    if shutil.which("xvfb-run") is None and not os.environ.get("DISPLAY"):
        pytest.skip("no display and no xvfb-run")
    path = tmp_path / "window.mcap"
    command = [str(cli), "view", "vision1", "--exit-after", "6", "--mcap", str(path),
               "--out", str(tmp_path)]
    if not os.environ.get("DISPLAY"):
        command = ["xvfb-run", "-a", "-s", "-screen 0 1600x900x24", *command]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    got = messages(path, ProtobufDecoders())
    assert set(got) == set(FOXGLOVE_CHANNELS)
    joints = [t for _, t, _ in got["/joints"]]
    assert len(joints) >= 30 and joints == sorted(joints)
    # A frame pair at every capture instant, in the window too (it renders every one).
    assert all(abs((b - a) - 1e9 / 30) < 1e3 for a, b in zip(joints, joints[1:]))


def _frames(sock) -> list:
    """WebSocket frames until none comes for a while."""
    got = []
    while True:
        try:
            got.append(sock.recv(timeout=2.0))
        except TimeoutError:
            return got


def test_live_server_advertises_every_channel_and_sends_each(tmp_path):
    websockets = pytest.importorskip("websockets.sync.client")
    with armsight.Sim("vision1") as sim:
        sim.record(live="127.0.0.1:0")
        port = sim.live_port
        assert port
        with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as sock:
            advertised = {}
            for frame in _frames(sock):
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "advertise":
                        advertised.update({c["id"]: c["topic"] for c in message["channels"]})
            assert set(advertised.values()) == set(FOXGLOVE_CHANNELS)
            subscriptions = [{"id": i, "channelId": c} for i, c in enumerate(advertised)]
            sock.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            time.sleep(0.5)
            for _ in range(5):
                sim.step_frame()
            seen = set()
            for frame in _frames(sock):
                if isinstance(frame, bytes) and frame[0] == 1:
                    subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                    seen.add(subscription)
            assert seen == {s["id"] for s in subscriptions}
        sim.stop_recording()


def test_a_slow_or_vanished_client_never_stalls_the_run():
    websockets = pytest.importorskip("websockets.sync.client")
    with armsight.Sim("vision2") as sim:
        sim.step_frame()
        started = time.perf_counter()
        for _ in range(30):
            sim.step_frame()
        alone = time.perf_counter() - started
        sim.record(live="127.0.0.1:0")
        url = f"ws://127.0.0.1:{sim.live_port}"
        # One client subscribes to everything and never reads; another goes mid-run.
        with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as slow, \
                websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as gone:
            for client in (slow, gone):
                advertised = []
                for frame in _frames(client):
                    if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                        advertised += [c["id"] for c in json.loads(frame)["channels"]]
                client.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i, "channelId": c} for i, c in enumerate(advertised)]}))
            started = time.perf_counter()
            for i in range(60):
                sim.step_frame()
                if i == 10:
                    gone.socket.close()
            served = (time.perf_counter() - started) / 2
            sim.stop_recording()
    print(f"30 frame pairs: {alone:.2f} s alone, {served:.2f} s while serving")
    # A stall would be the server waiting on the client that never reads (its socket fills in a
    # few frame pairs): the run would stop. The bound only tells a stall from a loaded machine.
    assert served < 5 * alone + 5.0, f"{served:.2f} s served against {alone:.2f} s alone"
