"""armsight.Sim against the command line's own outputs, and its behaviour as a Python object."""

import csv
import json
import subprocess
import sys
import threading

import cv2
import numpy as np
import pytest

import armsight


def run_cli(cli, *args):
    done = subprocess.run([str(cli), *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def vision1_run(cli, tmp_path_factory):
    """`armsight run vision1 --duration 1.5 --save-frames 1`: its rows by time and its folder."""
    out = tmp_path_factory.mktemp("vision1")
    run_cli(cli, "run", "vision1", "--duration", "1.5", "--save-frames", "1", "--quiet", "--out", str(out))
    with open(out / "timeseries.csv") as f:
        rows = {row["time"]: row for row in csv.DictReader(f)}
    return rows, out


def fmt(v):
    return f"{v:.9f}"


def test_truth_rows_and_images_equal_armsight_runs(vision1_run):
    rows, out = vision1_run
    names = ["joint1", "joint2", "joint3", "joint4"]
    compared = 0
    with armsight.Sim("vision1") as sim:
        assert sim.frame is None and sim.frame_time is None
        while sim.time < 1.4:
            sim.step_frame()
            truth = sim.truth()
            row = rows[fmt(truth["time"])]
            assert [fmt(v) for v in truth["angles"]] == [row[f"{n}_true"] for n in names]
            assert [fmt(v) for v in truth["commanded"]] == [row[f"{n}_cmd"] for n in names]
            assert [fmt(v) for v in truth["end_effector"]] == [row[f"ee_true_{a}"] for a in "xyz"]
            estimate = sim.estimate()
            assert estimate["time"] == truth["time"]
            assert [fmt(v) for v in estimate["angles"][1:]] == [row[f"{n}_est"] for n in names[1:]]
            for camera, image in zip(sim.camera_names, sim.images(bgr=True)):
                saved = cv2.imread(str(out / "frames" / f"{camera}_{sim.frame:06d}.png"))
                assert saved is not None
                assert np.array_equal(image, saved), f"{camera} frame {sim.frame}"
            compared += 1
    assert compared >= 35


def test_images_are_rgb_uint8_and_bgr_reverses_them():
    with armsight.Sim("vision1") as sim:
        sim.step_frame()
        rgb = sim.images()
        bgr = sim.images(bgr=True)
        assert len(rgb) == 2
        for a, b in zip(rgb, bgr):
            assert a.shape == (800, 800, 3) and a.dtype == np.uint8
            assert np.array_equal(a[..., ::-1], b)
        # The sky is pale blue: more blue than red in the top row.
        assert rgb[0][0, :, 2].mean() > rgb[0][0, :, 0].mean()


def test_camera_geometry_projects_the_true_markers_onto_their_blobs():
    with armsight.Sim("vision1") as sim:
        for _ in range(10):
            sim.step_frame()
        markers = armsight.fk(sim.truth()["angles"], world=True)["markers"]
        cameras = {c["name"]: c for c in sim.cameras()}
        checked = 0
        for d in sim.detections():
            if d["state"] != "whole":
                continue
            c = cameras[d["camera"]]
            assert c["K"].shape == (3, 3) and c["extrinsics"].shape == (4, 4)
            assert (c["width"], c["height"]) == (800, 800)
            p = c["extrinsics"] @ np.append(markers[d["marker"]], 1.0)
            u, v, w = c["K"] @ p[:3]
            # A sphere's blob centre lies a little off its centre's projection (perspective).
            assert np.hypot(u / w - d["centroid"][0], v / w - d["centroid"][1]) < 3.0, d
            checked += 1
        assert checked >= 6


def test_commands_move_the_joints_and_the_target_can_be_held():
    with armsight.Sim("ik-follow") as sim:
        goal = [0.5, 0.0, -0.3, 0.4]
        sim.command(goal)
        sim.step(120)
        joints = sim.joints()
        assert np.allclose(joints["commanded"], goal, atol=1e-9)
        assert np.allclose(joints["angles"], goal, atol=0.02)
        assert joints["names"] == sim.joint_names
        sim.set_target([1.0, 2.0, 7.0])
        sim.step(2)
        assert np.allclose(sim.target(), [1.0, 2.0, 7.0])
        for _ in range(10):
            sim.step_frame()
        assert np.linalg.norm(sim.located_target() - [1.0, 2.0, 7.0]) < 0.05
        sim.set_target(None)
        sim.command(None)
        ee = sim.end_effector()
        assert ee["from_angles"].shape == (3,)


def test_reset_repeats_the_images_and_the_numbers():
    with armsight.Sim("vision2") as sim:
        def run():
            seen = []
            for _ in range(4):
                sim.step_frame()
                seen.append((sim.frame, sim.images(), sim.truth(), sim.estimate()))
            return seen

        first = run()
        sim.reset()
        assert sim.time == 0.0 and sim.frame is None
        again = run()
    for a, b in zip(first, again):
        assert a[0] == b[0]
        assert all(np.array_equal(x, y) for x, y in zip(a[1], b[1]))
        assert np.array_equal(a[2]["angles"], b[2]["angles"])
        assert np.array_equal(a[3]["angles"], b[3]["angles"])


def test_bad_input_is_a_clear_exception(tmp_path):
    with pytest.raises(ValueError, match="no scenario `nope`"):
        armsight.Sim("nope")
    with pytest.raises(FileNotFoundError, match="missing.ron"):
        armsight.Sim(str(tmp_path / "missing.ron"))
    with pytest.raises(FileNotFoundError, match="cannot read"):
        armsight.Sim("vision1", robot=tmp_path / "missing.ron")
    bad = tmp_path / "bad.ron"
    bad.write_text("(name: \"bad\", duration: -1.0)")
    with pytest.raises(ValueError, match="bad.ron"):
        armsight.Sim(bad)
    with pytest.raises(ValueError, match="--no-capture|cameras"):
        armsight.Sim("ik-follow", capture=False)
    with armsight.Sim("vision1", capture=False) as sim:
        with pytest.raises(ValueError, match="4 joints"):
            sim.command([0.0, 0.0])
        with pytest.raises(ValueError, match="joint2: 3 rad is outside its limits"):
            sim.command([0.0, 3.0, 0.0, 0.0])
        with pytest.raises(ValueError, match="sequence of joint angles"):
            sim.command("up")
        with pytest.raises(ValueError, match="0 or more"):
            sim.step(-1)
        with pytest.raises(RuntimeError, match="capture=False"):
            sim.images()
        with pytest.raises(ValueError, match="no row recorded"):
            sim.truth(123.0)
        sim.step_frame()
        assert sim.estimate() is None
    with pytest.raises(ValueError, match="closed"):
        sim.step()
    with armsight.Sim("occlusion", capture=False) as held:
        with pytest.raises(ValueError, match="no target to move"):
            held.set_target([0.0, 0.0, 1.0])
        assert held.target() is None
    sim.close()  # idempotent
    assert sim.closed
    with pytest.raises(ValueError, match="robot `ivr2021` has 4 joints"):
        armsight.fk([0.0, 0.0])
    with pytest.raises(ValueError, match="--freeze j9: no such joint"):
        armsight.ik([1.0, 2.0, 5.0], freeze=["j9"])
    with pytest.raises(ValueError, match="three numbers"):
        armsight.ik([1.0, 2.0])


def test_a_panic_becomes_an_exception_and_the_sim_refuses_further_use():
    sim = armsight.Sim("vision1", capture=False)
    with pytest.raises(RuntimeError, match="armsight panicked: on purpose"):
        sim._panic("on purpose")
    with pytest.raises(RuntimeError, match="can no longer be used"):
        sim.step()
    sim.close()


def test_fk_and_ik_answer_as_the_command_line(cli):
    q = [0.3, -0.2, 0.5, 0.7]
    line = json.loads(run_cli(cli, "fk", *map(str, q), "--json", "--world"))
    ours = armsight.fk(q, world=True)
    assert ours["end_effector"].tolist() == line["end_effector"]
    assert {k: v.tolist() for k, v in ours["markers"].items()} == line["markers"]
    line = json.loads(run_cli(cli, "ik", "2.0", "1.0", "6.0", "--freeze", "j2", "--json"))
    ours = armsight.ik([2.0, 1.0, 6.0], freeze=["j2"])
    assert ours["q"].tolist() == line["q"]
    assert ours["reachable"] == line["reachable"] and ours["residual_m"] == line["residual_m"]


def test_two_sims_side_by_side_do_not_disturb_each_other():
    def alone(name, frames):
        with armsight.Sim(name) as sim:
            out = []
            for _ in range(frames):
                sim.step_frame()
                out.append((sim.truth()["angles"], sim.images()[0]))
            return out

    expected = {name: alone(name, 3) for name in ("vision1", "vision2")}
    # Interleaved on one thread.
    with armsight.Sim("vision1") as a, armsight.Sim("vision2") as b:
        for i in range(3):
            a.step_frame()
            b.step_frame()
            for sim, name in ((a, "vision1"), (b, "vision2")):
                angles, image = expected[name][i]
                assert np.array_equal(sim.truth()["angles"], angles)
                assert np.array_equal(sim.images()[0], image)
    # On two threads at once.
    results = {}

    def worker(name):
        results[name] = alone(name, 3)

    threads = [threading.Thread(target=worker, args=(n,)) for n in expected]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for name, seen in results.items():
        for (a1, i1), (a2, i2) in zip(seen, expected[name]):
            assert np.array_equal(a1, a2) and np.array_equal(i1, i2)


def test_the_type_stubs_match_the_module(tmp_path):
    # mypy's stubtest imports the module and compares every name, signature and default.
    done = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "armsight"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
