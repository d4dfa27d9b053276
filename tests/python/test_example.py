"""examples/python/compare_methods.py at small sizes: the figure exists (a PNG of the size asked), and its
points are the command line's numbers for the same runs (issue 16)."""
import csv
import json
import os
import subprocess
import sys

from conftest import PYTHON_DIR, SOURCE_DIR, coordinator, scene

SCRIPT = os.path.join(SOURCE_DIR, "examples", "python", "compare_methods.py")


def test_compare_methods_draws_the_command_lines_numbers(tmp_path):
    out = tmp_path / "study"
    done = subprocess.run([sys.executable, SCRIPT, "--steps", "0.01,0.005", "--end-time", "0.5", "--repeat", "1",
                           "--out", str(out)], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=PYTHON_DIR))
    assert done.returncode == 0, done.stderr
    png = out / "work_precision.png"
    with open(png, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image
    assert matplotlib.image.imread(str(png)).shape[:2] == (450, 1100)  # figsize 11 x 4.5 in at 100 dpi
    with open(out / "compare_methods.csv", newline="") as f:
        points = list(csv.DictReader(f))
    assert [(p["solver"], p["h"]) for p in points] == [
        (s, h) for s in ("staggered", "staggered-projected", "baumgarte", "penalty") for h in ("0.01", "0.005")]
    # Each point against the coordinator's own run of the same configuration (as sweep runs it: direct, rows
    # every max(h, 0.01) s, the reference of tests/reference/); the study keeps sweep.csv's 6 digits.
    for p in points:
        run_dir = tmp_path / ("cli-%s-%s" % (p["solver"], p["h"]))
        args = ["--scene", scene("slider_crank.pbtxt"), "--constraint-solver", p["solver"], "--step", p["h"],
                "--end-time", "0.5", "--output-interval", "0.01", "--transport", "direct", "--no-plot", "--no-report",
                "--reference", os.path.join(SOURCE_DIR, "tests", "reference", "ref_slider_crank.csv"),
                "--eps", p["eps"], "--tol", "1e-10", "--max-passes", "30", "--out", run_dir]
        done = coordinator(*args, check=False)
        with open(run_dir / "summary.json") as f:
            summary = json.load(f)
        assert p["status"] == summary["status"].replace(",", ";")  # sweep.csv's cells hold no commas
        # ok, except penalty at eps = 1e-3 and h = 0.01, whose constraint rate rings (omega h near 1; the
        # velocity-level check, docs/method.md 5.13): ok_with_warnings, exit 3.
        if p["solver"] == "penalty" and p["h"] == "0.01":
            assert summary["status"].startswith("ok_with_warnings: the velocity-level"), summary["status"]
            assert done.returncode == 3, done.stderr
        else:
            assert summary["status"] == "ok" and done.returncode == 0, done.stderr
        for key in ("trajectory_error_max", "max_constraint_violation", "passes_mean"):
            assert float(p[key]) == float("%.6g" % summary[key]), (p["solver"], p["h"], key, p[key], summary[key])
        assert int(p["steps"]) == summary["steps"] == round(0.5 / float(p["h"]))
    # What the figure shows: staggered's error falls about 4x per halving of h (second order), and penalty
    # at eps = 1e-3 stays at its eps-sized error whatever h.
    error = {(p["solver"], p["h"]): float(p["trajectory_error_max"]) for p in points}
    assert 3.0 <= error[("staggered", "0.01")] / error[("staggered", "0.005")] <= 5.0
    assert error[("penalty", "0.005")] > 10 * error[("staggered", "0.01")]
