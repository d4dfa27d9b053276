#!/usr/bin/env python3
"""The slider-crank under four constraint solvers: a work-precision study with stagger.sweep and matplotlib.

    PYTHONPATH=build/python /usr/bin/python3 examples/python/compare_methods.py [--steps 0.01,0.005,...]
        [--end-time T] [--repeat R] [--transport direct] [--out results/compare_methods]

For each solver (staggered, staggered-projected, baumgarte, and penalty at eps = 1e-3, the smallest eps at
which one-pass-per-iteration penalty stays stable on the crank at h = 0.01, docs/method.md 5.6) it runs the
sweep tool's grid over the steps h (the runs of `sweep --scene scenes/slider_crank.pbtxt --constraint-solver S
--step ...`), against tests/reference/ref_slider_crank.csv, and writes

    OUT/work_precision.png   the trajectory error against the wall time (median over the repetitions), and
                             max |Phi| against h, one curve per solver
    OUT/compare_methods.csv  the points: solver, h, eps, steps, passes_mean, wall_time_s (median),
                             trajectory_error_max, max_constraint_violation (as sweep.csv has them)
"""
import argparse
import csv
import os
import statistics

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402

import stagger  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The four solvers and their eps (None: the sweep tool's default, 1e-8; the Baumgarte methods do not use it).
SOLVERS = [("staggered", None), ("staggered-projected", None), ("baumgarte", None), ("penalty", 1e-3)]
COLUMNS = ["solver", "h", "eps", "steps", "passes_mean", "wall_time_s", "trajectory_error_max",
           "max_constraint_violation", "status"]


def study(steps, end_time, repeat, transport, out):
    """One sweep per solver; the points as dicts (COLUMNS), the wall time the median over the repetitions."""
    points = []
    for solver, eps in SOLVERS:
        rows = stagger.sweep([os.path.join(ROOT, "scenes", "slider_crank.pbtxt")], solvers=[solver], h=steps,
                             eps=None if eps is None else [eps], end_time=end_time, repeat=repeat,
                             transports=[transport], reference_dir=os.path.join(ROOT, "tests", "reference"),
                             out=os.path.join(out, solver), report=False, dataframe=False)
        for h in steps:
            runs = [r for r in rows if r["h"] == float("%.6g" % h)]
            first = runs[0]
            points.append({"solver": solver, "h": first["h"], "eps": first["eps"], "steps": first["steps"],
                           "passes_mean": first["passes_mean"],
                           "wall_time_s": statistics.median(r["wall_time_s"] for r in runs),
                           "trajectory_error_max": first["trajectory_error_max"],
                           "max_constraint_violation": first["max_constraint_violation"],
                           "status": first["status"]})
    return points


def plot(points, path, end_time):
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    for solver, _ in SOLVERS:
        mine = [p for p in points if p["solver"] == solver and p["status"] == "ok"]
        label = solver if solver != "penalty" else "penalty eps=%g" % mine[0]["eps"] if mine else solver
        left.loglog([p["wall_time_s"] for p in mine], [p["trajectory_error_max"] for p in mine], "o-", label=label)
        right.loglog([p["h"] for p in mine], [max(p["max_constraint_violation"], 1e-16) for p in mine], "o-",
                     label=label)
    left.set(xlabel="wall time (s, median)", ylabel="max |q - q_ref|",
             title="slider-crank, %g s: error against work" % end_time)
    right.set(xlabel="h (s)", ylabel="max |Phi|", title="constraint violation against h")
    for axes in (left, right):
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", default="0.01,0.005,0.0025,0.00125", help="the steps h (s), comma-separated")
    parser.add_argument("--end-time", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--transport", default="direct")
    parser.add_argument("--out", default="results/compare_methods")
    args = parser.parse_args()
    steps = [float(x) for x in args.steps.split(",")]
    os.makedirs(args.out, exist_ok=True)
    points = study(steps, args.end_time, args.repeat, args.transport, args.out)
    with open(os.path.join(args.out, "compare_methods.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(points)
    png = os.path.join(args.out, "work_precision.png")
    plot(points, png, args.end_time)
    for p in points:
        print("%-20s h=%-8g error %-10.3g max|Phi| %-10.3g %.4f s" % (p["solver"], p["h"], p["trajectory_error_max"],
                                                                      p["max_constraint_violation"], p["wall_time_s"]))
    print("compare_methods: %s and %s" % (png, os.path.join(args.out, "compare_methods.csv")))


if __name__ == "__main__":
    main()
