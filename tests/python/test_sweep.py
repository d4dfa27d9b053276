"""stagger.sweep runs the sweep tool's grid (coordinator/src/sweep_main.cpp, the same library code): the same
rows as `sweep` with the same options, timing columns aside (issue 16)."""
import os
import subprocess

from conftest import BIN_DIR, SOURCE_DIR, read_csv, scene

TIMING = ("wall_time_s", "us_per_step")


def test_sweep_rows_are_the_sweep_tools(stagger, tmp_path):
    reference_dir = os.path.join(SOURCE_DIR, "tests", "reference")
    args = ["--scene", "%s,%s" % (scene("pendulum.pbtxt"), scene("slider_crank.pbtxt")),
            "--constraint-solver", "staggered,baumgarte", "--step", "0.01,0.005", "--end-time", "0.5",
            "--repeat", "1", "--reference-dir", reference_dir, "--no-report"]
    done = subprocess.run([os.path.join(BIN_DIR, "sweep"), *args, "--out", str(tmp_path / "tool")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    header, tool_rows = read_csv(tmp_path / "tool" / "sweep.csv")
    rows = stagger.sweep([scene("pendulum.pbtxt"), scene("slider_crank.pbtxt")], solvers=["staggered", "baumgarte"],
                         h=[0.01, 0.005], end_time=0.5, repeat=1, reference_dir=reference_dir,
                         out=tmp_path / "py", report=False, dataframe=False)
    assert isinstance(rows, list) and len(rows) == len(tool_rows) == 8
    assert list(rows[0].keys()) == header
    _, py_rows = read_csv(tmp_path / "py" / "sweep.csv")
    for tool, py, as_dict in zip(tool_rows, py_rows, rows):
        for j, column in enumerate(header):
            if column not in TIMING:
                assert py[j] == tool[j], "%s: %s against the tool's %s" % (column, py[j], tool[j])
        assert as_dict["steps"] == int(tool[header.index("steps")])
        assert as_dict["max_constraint_violation"] == float(tool[header.index("max_constraint_violation")])
        assert as_dict["status"] == "ok"
    # The grid's order is the tool's: scene, then method, then h.
    assert [(r["scene"], r["method"], r["h"]) for r in rows[:4]] == [
        ("pendulum", "staggered", 0.01), ("pendulum", "staggered", 0.005),
        ("pendulum", "baumgarte", 0.01), ("pendulum", "baumgarte", 0.005)]
    # The pendulum's error against ref_pendulum.csv falls with h (second order: about 4x per halving).
    ratio = rows[0]["trajectory_error_max"] / rows[1]["trajectory_error_max"]
    assert 3.0 <= ratio <= 5.0, ratio


def test_sweep_refuses_a_scene_that_does_not_load(stagger, tmp_path):
    import pytest
    with pytest.raises(stagger.SceneError, match="nosuch.pbtxt"):
        stagger.sweep([str(tmp_path / "nosuch.pbtxt")], out=tmp_path / "sweep", repeat=1)


def test_plot_sweep_draws_the_medians_of_each_curve(stagger, tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    rows = stagger.sweep(scene("pendulum.pbtxt"), solvers=["staggered", "baumgarte"], h=[0.01, 0.005], end_time=0.2,
                         repeat=3, out=tmp_path / "sweep", report=False, dataframe=False,
                         reference_dir=os.path.join(SOURCE_DIR, "tests", "reference"))
    assert len(rows) == 12  # 2 solvers x 2 steps x 3 repetitions
    ax = stagger.plot_sweep(rows)
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert sorted(lines) == ["baumgarte", "staggered"]
    for label, line in lines.items():
        for h, x, y in zip((0.005, 0.01), line.get_xdata(), line.get_ydata()):
            mine = [r for r in rows if r["label"] == label and r["h"] == h]
            assert x == sorted(r["wall_time_s"] for r in mine)[1]  # the median of three
            assert y == mine[0]["trajectory_error_max"]
    ax.figure.savefig(tmp_path / "wp.png")
    assert (tmp_path / "wp.png").stat().st_size > 10000


def test_ctrl_c_stops_a_sweep_after_the_run_in_progress(tmp_path):
    import signal
    import sys
    import time
    from conftest import PYTHON_DIR
    out = tmp_path / "long"
    code = ("import stagger\n"
            "try:\n"
            "    stagger.sweep(%r, solvers=['staggered', 'baumgarte'], end_time=10000.0, repeat=1, out=%r, report=False,"
            " transports=['ipc'])\n"
            "except KeyboardInterrupt:\n"
            "    print('KeyboardInterrupt')\n" % (scene("pendulum.pbtxt"), str(out)))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=dict(os.environ, PYTHONPATH=PYTHON_DIR))
    trajectory = out / "runs" / "0" / "trajectory.csv"
    start = time.monotonic()
    while time.monotonic() - start < 20:  # the first run is stepping
        if trajectory.exists() and trajectory.read_text().count("\n") >= 3:
            break
        time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    stdout, stderr = child.communicate(timeout=20)
    assert child.returncode == 0 and stdout.strip() == "KeyboardInterrupt", stderr
    header, rows = read_csv(out / "sweep.csv")  # written with the runs so far: the first, interrupted
    assert len(rows) == 1 and not (out / "runs" / "1").exists()
    assert rows[0][header.index("status")].startswith("interrupted: stopped by SIGINT after step ")
