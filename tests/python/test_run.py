"""stagger.run against the command line: the same files, the same numbers (bit for bit), the same error
messages; the GIL released during a run; Ctrl-C stops the module processes (issue 16)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import PYTHON_DIR, SOURCE_DIR, coordinator, read_csv, scene

# The crank for 0.5 s at the scene's h = 0.01: 50 steps, every column populated.
CRANK = ["--scene", scene("slider_crank.pbtxt"), "--end-time", "0.5", "--no-plot", "--no-report"]


def test_a_spatial_scene_has_seven_coordinates_and_six_velocities_per_body(stagger, tmp_path):
    # scenes/heavy_top.pbtxt: one rigid body, q = (x, y, z, e0, e1, e2, e3), v = (vx, vy, vz, w1, w2, w3).
    r = stagger.run(scene("heavy_top.pbtxt"), end_time=0.1, transport="direct", out=tmp_path / "top", plot=False, report=False)
    assert r.status == "ok"
    assert r.q_names == ["top.x", "top.y", "top.z", "top.e0", "top.e1", "top.e2", "top.e3"]
    assert r.v_names == ["top.vx", "top.vy", "top.vz", "top.w1", "top.w2", "top.w3"]
    assert r.row_names == ["ball.1", "ball.2", "ball.3"]
    assert r.q.shape == (len(r.t), 7) and r.v.shape == (len(r.t), 6)
    # The orientation stays a unit quaternion (docs/method.md 1.2).
    np.testing.assert_allclose(np.linalg.norm(r.q[:, 3:7], axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(r.v[0], [0.0, 0.4887365606043267, 0.0, -0.9774731212086534, 0.0, 50.0])


def test_run_arrays_are_the_command_lines_trajectory_bit_for_bit(stagger, tmp_path):
    cli_out, py_out = tmp_path / "cli", tmp_path / "py"
    coordinator(*CRANK, "--transport", "direct", "--out", cli_out)
    r = stagger.run(scene("slider_crank.pbtxt"), end_time=0.5, transport="ipc", out=py_out, plot=False, report=False)
    header, rows = read_csv(cli_out / "trajectory.csv")
    assert r.status == "ok"
    assert len(r.t) == len(rows) == 51
    assert r.q_names == ["theta", "phi", "x", "y"] and r.row_names == ["crank_pin.1", "crank_pin.2", "slider"]
    # Every number of the command line's file, read by the csv module here, equals the array's (==, not a
    # tolerance: ipc and direct give the same bits, README "Transports").
    for j, name in enumerate(header):
        if name == "events":
            assert r.events == [row[j] for row in rows]
            continue
        expected = np.array([float(row[j]) for row in rows])
        np.testing.assert_array_equal(r[name], expected, err_msg=name)
    np.testing.assert_array_equal(r.q[:, 2], np.array([float(row[header.index("x")]) for row in rows]))
    np.testing.assert_array_equal(r.lam[:, 2], np.array([float(row[header.index("lambda_slider")]) for row in rows]))
    np.testing.assert_array_equal(r.passes, np.array([int(row[header.index("passes")]) for row in rows]))
    np.testing.assert_array_equal(r.dt, np.full(50, 0.01) + (r.t[1:] - r.t[:-1] - 0.01))  # t = k h, not summed
    assert np.max(np.abs(r.dt - 0.01)) <= 1e-15
    with open(cli_out / "summary.json") as f:
        cli_summary = json.load(f)
    assert r.summary["transport"] == "ipc" and cli_summary["transport"] == "direct"
    assert r.summary["max_constraint_violation"] == cli_summary["max_constraint_violation"]
    assert r.summary["passes_mean"] == cli_summary["passes_mean"]
    assert r.summary["max_constraint_violation"] == np.max(r.max_abs_phi)


def first_python3_on_path():
    # The issue writes `python3`: the first one on PATH, which need not be the interpreter running the tests
    # (on this machine a pyenv 3.11 without numpy, which the package then takes from Debian's folder).
    found = shutil.which("python3")
    if found is None:
        pytest.skip("no python3 on PATH")
    version = subprocess.run([found, "-c", "import sys; print(sys.version_info[:2] == %r)" % (sys.version_info[:2],)],
                             capture_output=True, text=True, timeout=30).stdout.strip()
    if version != "True":
        pytest.skip("python3 on PATH (%s) is another minor version than the module's %d.%d" % ((found,) + sys.version_info[:2]))
    return found


@pytest.mark.parametrize("interpreter", ["sys.executable", "python3 on PATH"])
def test_done_means_command_prints_the_summary_figure(tmp_path, interpreter):
    # The command, from a folder holding scenes/ (the README runs it from the source tree).
    python = sys.executable if interpreter == "sys.executable" else first_python3_on_path()
    os.symlink(os.path.join(SOURCE_DIR, "scenes"), tmp_path / "scenes")
    code = ("import stagger; r = stagger.run('scenes/slider_crank.pbtxt', end_time=0.5, plot=False, report=False); "
            "print(r.summary['max_constraint_violation'])")
    done = subprocess.run([python, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=PYTHON_DIR))
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "results" / "slider_crank-staggered" / "summary.json") as f:
        assert float(done.stdout) == json.load(f)["max_constraint_violation"]


PENDULUM = {  # scenes/pendulum.pbtxt as a dict (protobuf's JSON mapping of proto/scene.proto)
    "name": "pendulum",
    "bodies": [{"name": "bob", "particle": {"mass": 1.0}, "coordinate_names": ["x", "y"],
                "velocity_names": ["vx", "vy"], "initial_position": [1.0, 0.0], "initial_velocity": [0.0, 0.0]}],
    "constraints": [{"name": "rod", "distance": {"a": {"body": "bob"}, "b": {"body": "ground", "at": {"x": 0, "y": 0}},
                                                 "length": 1.0, "form": "SQUARED"}}],
    "forces": [{"name": "gravity", "gravity": {"g": {"x": 0, "y": -9.81}}}],
    "solver": {"step": 0.01, "end_time": 10.0, "constraint_solver": "staggered", "eps": 1e-8, "tol": 1e-10,
               "max_passes": 30, "predictor": 1},
}


def test_a_dict_scene_runs_as_its_file(stagger, tmp_path):
    a = stagger.run(PENDULUM, end_time=1.0, transport="direct", out=tmp_path / "dict", plot=False, report=False)
    b = stagger.run(scene("pendulum.pbtxt"), end_time=1.0, transport="direct", out=tmp_path / "file", plot=False,
                    report=False)
    assert a.summary["n"] == 2 and a.summary["m"] == 1 and len(a.t) == 101
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.lam, b.lam)
    # The rod's length holds to the staggered scheme's drift: |Phi| = |x^2 + y^2 - 1| from q itself.
    np.testing.assert_allclose(a.phi[:, 0], a.q[:, 0] ** 2 + a.q[:, 1] ** 2 - 1.0, rtol=0, atol=1e-15)


def test_bad_scene_raises_the_command_lines_message(stagger, tmp_path):
    bad = tmp_path / "bad.pbtxt"
    with open(scene("pendulum.pbtxt")) as f:
        bad.write_text(f.read().replace('a { body: "bob" }', 'a { body: "bib" }'))
    done = coordinator("--scene", bad, "--no-plot", "--out", tmp_path / "cli", check=False)
    assert done.returncode == 2
    message = done.stderr.strip().splitlines()[-1]
    assert message.startswith("coordinator: ")
    with pytest.raises(stagger.SceneError) as caught:
        stagger.run(bad, out=tmp_path / "py", plot=False)
    assert str(caught.value) == message[len("coordinator: "):]
    assert "bad.pbtxt:17:" in str(caught.value) and "constraints[0].distance.a.body: unknown body 'bib'" in str(caught.value)
    assert caught.value.code == "bad_scene"


def test_bad_dict_names_the_field(stagger, tmp_path):
    scene_dict = json.loads(json.dumps(PENDULUM))
    scene_dict["bodies"][0]["particle"]["mass"] = 0.0
    with pytest.raises(stagger.SceneError, match=r"bodies\[0\]\.particle\.mass.*must be > 0"):
        stagger.run(scene_dict, out=tmp_path / "zero", plot=False)
    scene_dict["bodies"][0]["particle"] = {"mas": 1.0}
    with pytest.raises(stagger.SceneError, match=r"<dict>: JSON: .*mas"):
        stagger.run(scene_dict, out=tmp_path / "typo", plot=False)
    # A solver name is the constraint module's to know (a module of one's own may have others): the handshake
    # refuses it, a run that failed (the command line's exit status 1).
    with pytest.raises(stagger.RunError, match="unknown constraint solver 'nosuch'") as caught:
        stagger.run(PENDULUM, solver="nosuch", out=tmp_path / "solver", plot=False, report=False)
    assert caught.value.result.status.startswith("handshake: ") and caught.value.result.exit_status == 1


def test_a_failed_run_raises_with_its_rows(stagger, tmp_path):
    # Penalty at eps = 1e-8 staggered in one pass diverges (docs/method.md 5.6: eps below delta^2 |S|).
    with pytest.raises(stagger.RunError, match="diverged") as caught:
        stagger.run(scene("pendulum.pbtxt"), solver="penalty", eps=1e-8, max_passes=1, transport="direct",
                    out=tmp_path / "div", plot=False, report=False)
    r = caught.value.result
    assert r.status.startswith("solver_failed") and r.exit_status == 1
    assert len(r.t) == r.summary["steps"] + 1 and np.max(r.max_abs_phi) <= 1.0  # committed rows only


def test_the_gil_is_released_during_a_run(stagger, tmp_path):
    # A direct run of 20000 pendulum steps takes about 0.2 s; Python code in this thread must go on meanwhile.
    ticks, done = [0], threading.Event()

    def work():
        stagger.run(scene("pendulum.pbtxt"), end_time=200.0, transport="direct", out=tmp_path / "gil", plot=False,
                    report=False)
        done.set()

    worker = threading.Thread(target=work)
    worker.start()
    while not done.is_set():
        ticks[0] += 1
    worker.join()
    with open(tmp_path / "gil" / "summary.json") as f:
        wall = json.load(f)["wall_time_s"]
    assert wall > 0.05
    assert ticks[0] > 1000, "the main thread ran %d loop iterations during a %.2f s run" % (ticks[0], wall)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_ctrl_c_raises_keyboard_interrupt_and_stops_the_modules(tmp_path):
    out = tmp_path / "long"
    code = ("import stagger\n"
            "try:\n"
            "    stagger.run(%r, end_time=10000.0, transport='ipc', out=%r, plot=False, report=False)\n"
            "except KeyboardInterrupt:\n"
            "    print('KeyboardInterrupt')\n" % (scene("pendulum.pbtxt"), str(out)))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=dict(os.environ, PYTHONPATH=PYTHON_DIR))
    start = time.monotonic()
    trajectory = out / "trajectory.csv"
    while time.monotonic() - start < 20:  # rows are flushed about every second: it is stepping
        if trajectory.exists() and trajectory.read_text().count("\n") >= 3:
            break
        time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    stdout, stderr = child.communicate(timeout=20)
    assert child.returncode == 0, stderr
    assert stdout.strip() == "KeyboardInterrupt"
    with open(out / "summary.json") as f:
        summary = json.load(f)
    assert summary["status"].startswith("interrupted: stopped by SIGINT after step "), summary["status"]
    assert not _alive(summary["dynamics_pid"]) and not _alive(summary["constraint_pid"])
    header, rows = read_csv(trajectory)
    assert len(rows) >= 2 and all(len(row) == len(header) for row in rows)
    assert trajectory.read_text().endswith("\n")


def test_nonconverged_steps_warn_as_the_command_line_does(stagger, tmp_path):
    # Two passes cannot reach tol = 1e-14 on the pendulum: every step but the first (from rest) ends non-converged (README, status).
    args = dict(end_time=0.1, max_passes=2, tol=1e-14, transport="direct", plot=False, report=False)
    done = coordinator("--scene", scene("pendulum.pbtxt"), "--end-time", "0.1", "--max-passes", "2", "--tol", "1e-14",
                       "--transport", "direct", "--no-plot", "--no-report", "--out", tmp_path / "cli", check=False)
    assert done.returncode == 3
    with pytest.warns(stagger.NonConvergedWarning, match="ok_with_warnings: 9 of 10 steps did not converge within max_passes 2"):
        r = stagger.run(scene("pendulum.pbtxt"), out=tmp_path / "py", **args)
    assert r.exit_status == 3
    with open(tmp_path / "cli" / "summary.json") as f:
        assert r.status == json.load(f)["status"]


def test_every_transport_gives_the_same_bits(stagger, tmp_path):
    # README "Transports": bit-identical across the five; from Python the same (the module processes are the
    # build's executables for ipc, shm and tcp, the built-in modules in this process for inproc and direct).
    runs = {t: stagger.run(scene("slider_crank.pbtxt"), end_time=1.0, transport=t, out=tmp_path / t, plot=False,
                           report=False) for t in ("ipc", "shm", "tcp", "inproc", "direct")}
    for transport, r in runs.items():
        assert r.summary["transport"] == transport and r.status == "ok"
        for name in ("q", "v", "lam", "phi", "passes"):
            np.testing.assert_array_equal(getattr(r, name), getattr(runs["direct"], name), err_msg=transport + " " + name)
    assert runs["ipc"].summary["dynamics_pid"] != runs["ipc"].summary["constraint_pid"]
    assert runs["direct"].summary["dynamics_pid"] == runs["direct"].summary["constraint_pid"] == os.getpid()


def test_subsystems_run_in_their_own_processes_and_give_the_same_bits(stagger, tmp_path):
    # docs/scaling.md "Subsystems": chain:20 in 2 dynamics modules over ipc is the one-module run, bit for bit.
    common = dict(end_time=0.2, plot=False, report=False)
    split = stagger.run("chain:20", subsystems=2, transport="ipc", out=tmp_path / "split", **common)
    whole = stagger.run("chain:20", subsystems=1, transport="direct", out=tmp_path / "whole", **common)
    assert split.summary["subsystems"] == ["1", "2"] and whole.summary["subsystems"] == []
    pids = split.summary["subsystem_pids"]
    assert len(set(pids)) == 2 and split.summary["constraint_pid"] not in pids and os.getpid() not in pids
    for name in ("q", "v", "lam"):
        np.testing.assert_array_equal(getattr(split, name), getattr(whole, name), err_msg=name)
    with pytest.raises(stagger.SceneError, match="the scene has only 20 bodies"):
        stagger.run("chain:20", subsystems=21, out=tmp_path / "bad", **common)


def test_resume_continues_bit_identical_to_an_uninterrupted_run(stagger, tmp_path):
    # The command line's --checkpoint-every and --resume (README): 1 s with checkpoints, then resumed to 2 s, is
    # the 2 s run to the bit.
    common = dict(transport="ipc", plot=False, report=False)
    stagger.run(scene("slider_crank.pbtxt"), end_time=1.0, checkpoint_every=50, out=tmp_path / "part", **common)
    resumed = stagger.run(resume=tmp_path / "part", end_time=2.0, **common)
    whole = stagger.run(scene("slider_crank.pbtxt"), end_time=2.0, out=tmp_path / "whole", **common)
    assert resumed.status == "ok" and len(resumed.t) == len(whole.t) == 201
    np.testing.assert_array_equal(resumed.q, whole.q)
    np.testing.assert_array_equal(resumed.lam, whole.lam)
    with pytest.raises(stagger.SceneError, match="h cannot be given with resume"):
        stagger.run(resume=tmp_path / "part", h=0.001, **common)
