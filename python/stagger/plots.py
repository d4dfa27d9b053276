"""The work-precision plot of a sweep in one call (matplotlib, imported only here)."""
import statistics


def plot_sweep(rows, x="wall_time_s", y="trajectory_error_max", ax=None, by="label", loglog=True):
    """One curve per `by` (the sweep's curve label: the method and what varies) through the rows of stagger.sweep
    (a list of dicts or a DataFrame) that finished: x against y, x the median over the repetitions of a
    configuration (as the sweep tool's diagrams), y that of its first repetition. Returns the axes."""
    import matplotlib.pyplot as plt

    if hasattr(rows, "to_dict"):
        rows = rows.to_dict("records")
    if ax is None:
        ax = plt.figure().add_subplot()
    curves = {}
    for r in rows:
        if r["status"] != "ok" and not str(r["status"]).startswith("ok_with_warnings"):
            continue
        point = curves.setdefault(r[by], {}).setdefault(r["rtol"] if r.get("rtol") else r["h"], {"x": [], "y": None})
        point["x"].append(r[x])
        if point["y"] is None:
            point["y"] = r[y]
    for name, points in curves.items():
        keys = sorted(points)
        xs = [statistics.median(points[k]["x"]) for k in keys]
        ys = [points[k]["y"] for k in keys]
        (ax.loglog if loglog else ax.plot)(xs, ys, "o-", label=name)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax
