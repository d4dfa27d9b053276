"""examples/python_solver: a constraint module written in Python from docs/method.md and docs/protocol.md alone,
started with coordinator --constraint-module, against the built-in solvers (issue 16): penalty identical to the
last bit, staggered within 1e-12 relative, over ipc and tcp."""
import json
import os

import pytest

from conftest import coordinator, read_csv, scene

SOLVER = os.path.join(os.environ.get("STAGGER_EXAMPLES_DIR", ""), "python_solver", "stagger_python_solver")


def run_pair(tmp_path, name, args, transport):
    """The built-in constraint module and the Python one on the same run; both trajectories and summaries."""
    common = [*args, "--transport", transport, "--no-plot", "--no-report"]
    # Exit 0 (ok) or 3 (ok_with_warnings: penalty at eps = 1e-3 on the crank at h = 0.01 rings, which the
    # velocity-level check reports, docs/method.md 5.13), and the same on both sides.
    builtin = coordinator(*common, "--out", tmp_path / (name + "-builtin"), check=False)
    python = coordinator(*common, "--out", tmp_path / (name + "-python"), "--constraint-module", SOLVER, check=False)
    assert builtin.returncode in (0, 3), builtin.stderr
    assert python.returncode == builtin.returncode, python.stderr
    out = []
    for side in ("builtin", "python"):
        header, rows = read_csv(tmp_path / ("%s-%s" % (name, side)) / "trajectory.csv")
        with open(tmp_path / ("%s-%s" % (name, side)) / "summary.json") as f:
            out.append((header, rows, json.load(f)))
    return out


def cond_close(a, b):
    # cond(S) is a diagnostic from an eigensolver (Eigen's there, LAPACK's here): the same to rounding.
    return abs(float(a) - float(b)) <= 1e-12 * abs(float(b))


@pytest.mark.parametrize("transport", ["ipc", "tcp"])
@pytest.mark.parametrize("scene_name,eps", [("slider_crank.pbtxt", "1e-3"), ("pendulum.pbtxt", "1e-3")])
def test_penalty_is_the_built_in_penalty_to_the_last_bit(tmp_path, transport, scene_name, eps):
    args = ["--scene", scene(scene_name), "--constraint-solver", "penalty", "--eps", eps, "--end-time", "1",
            "--max-passes", "50", "--tol", "1e-10"]
    (header, rows, summary), (header_p, rows_p, summary_p) = run_pair(tmp_path, "penalty", args, transport)
    assert header_p == header and len(rows_p) == len(rows) == 101
    assert summary_p["status"] == summary["status"]
    # The crank at eps = 1e-3, h = 0.01: the penalty oscillation is not resolved (omega h near 1) and the
    # velocity-level check says so (docs/method.md 5.13); the pendulum's is, and says ok.
    if scene_name == "slider_crank.pbtxt":
        assert summary["status"].startswith("ok_with_warnings: the velocity-level"), summary["status"]
    else:
        assert summary["status"] == "ok"
    assert summary_p["constraint_pid"] != summary["constraint_pid"]
    cond = header.index("cond_s")
    for row, row_p in zip(rows, rows_p):
        # Every cell but cond_s as text: the same 17 significant digits, the same double.
        assert row_p[:cond] + row_p[cond + 1:] == row[:cond] + row[cond + 1:], "t = %s" % row[0]
        assert cond_close(row_p[cond], row[cond]), (row_p[cond], row[cond])
    assert summary_p["passes_mean"] == summary["passes_mean"] > 1.0


@pytest.mark.parametrize("transport", ["ipc", "tcp"])
@pytest.mark.parametrize("scene_name,end_time,row_count", [("slider_crank.pbtxt", "1", 101), ("knife_edge.pbtxt", "0.2", 201)])
def test_staggered_is_the_built_in_staggered_within_1e_12(tmp_path, transport, scene_name, end_time, row_count):
    # The crank as the paper runs it (its scene: h = 0.01, eps = 1e-6, tol = 1e-8), and the knife edge, whose
    # nonholonomic row takes method.md 5.1's other form (delta eps on the diagonal, B a_free + g): the Python
    # module solves (D + delta^2 S) lambda = rhs with LAPACK's Cholesky, Stagger's with Eigen's.
    args = ["--scene", scene(scene_name), "--constraint-solver", "staggered", "--end-time", end_time]
    (header, rows, summary), (header_p, rows_p, summary_p) = run_pair(tmp_path, "staggered", args, transport)
    assert header_p == header and len(rows_p) == len(rows) == row_count
    assert summary_p["status"] == summary["status"] == "ok"
    n = summary["n"]
    q_scale = max(abs(float(r[j])) for r in rows for j in range(1, 1 + n))
    worst = {}
    for j, column_name in enumerate(header):
        if column_name == "events":
            continue
        column = [float(r[j]) for r in rows]
        # Relative to the column's largest magnitude (lambda and v cross zero); Phi is a difference of positions
        # (p_a - p_b, about 0.2 m on the crank) that cancels to 1e-4: |dPhi| <= |B| |dq|, so its scale is q's.
        is_phi = column_name.startswith("phi_") or column_name == "max_abs_phi"
        scale = q_scale if is_phi else max(abs(x) for x in column)
        if scale == 0.0:
            assert all(float(r[j]) == 0.0 for r in rows_p), column_name
            continue
        diff = max(abs(float(rp[j]) - x) for rp, x in zip(rows_p, column))
        assert diff <= 1e-12 * scale, "%s: %g of %g" % (column_name, diff, scale)
        kind = "phi" if is_phi else column_name.split("_")[0] if column_name.startswith("lambda_") else (
            "q" if 1 <= j <= n else "v" if n < j <= 2 * n else column_name)
        worst[kind] = max(worst.get(kind, 0.0), diff / scale)
    assert [r[header.index("passes")] for r in rows_p] == [r[header.index("passes")] for r in rows]
    print("staggered, %s over %s: largest differences relative to the column's magnitude: %s"
          % (scene_name, transport, ", ".join("%s %.2g" % kv for kv in sorted(worst.items()))))


def test_a_method_it_does_not_implement_is_refused_at_the_handshake(tmp_path):
    done = coordinator("--scene", scene("pendulum.pbtxt"), "--constraint-solver", "baumgarte", "--end-time", "0.1",
                       "--no-plot", "--no-report", "--timeout-ms", "5000", "--constraint-module", SOLVER,
                       "--out", tmp_path / "refused", check=False)
    assert done.returncode == 1
    assert "Hello.solver.method_name 'baumgarte': this module implements penalty, staggered" in done.stderr


def test_a_scene_with_events_is_refused_and_the_coordinator_names_the_exit(tmp_path):
    done = coordinator("--scene", scene("three_link_deploy_a.pbtxt"), "--constraint-solver", "staggered",
                       "--end-time", "0.1", "--no-plot", "--no-report", "--timeout-ms", "5000",
                       "--constraint-module", SOLVER, "--out", tmp_path / "events", check=False)
    assert done.returncode == 1
    assert "stagger_solver: scene 'three_link_deploy_a' has events" in done.stderr
    assert "exited with status 2 during Hello" in done.stderr
