"""Stagger from Python: the coordinator command line's runs and sweeps, their results as numpy arrays.

    import stagger
    r = stagger.run("scenes/slider_crank.pbtxt", solver="staggered", h=1e-3, transport="ipc")
    r.t, r.q, r.v, r.lam, r.phi, r.passes     # numpy arrays, the columns of trajectory.csv
    r.summary["max_constraint_violation"]     # summary.json as a dict
    r.status                                  # "ok", "ok_with_warnings: ...", ...

stagger.run calls the coordinator library's run_command, the command line's own run (docs/decisions.md 36):
the same three processes (transport ipc, shm or tcp; the module executables of the build), or the built-in
modules in this process (inproc, direct). It writes what the command line writes (trajectory.csv,
summary.json, report.html, in `out`, default results/<scene>-<method>) and reads it back. Keywords are the
command line's flags without '--' (--constraint-solver is `solver`, --step is `h`, --out is `out`).
"""
import csv
import json
import os
import threading
import warnings

try:
    import numpy as np
except ImportError:
    # numpy comes from Debian's python3-numpy (scripts/setup.sh), installed for /usr/bin/python3. Another
    # CPython of the same minor version (the one the extension below is built for: a pyenv 3.11 first on
    # PATH, say) loads it from Debian's folder; any other interpreter fails on the import as it would anyway.
    import sys as _sys
    _debian = "/usr/lib/python3/dist-packages"
    if not os.path.isdir(_debian) or _debian in _sys.path:
        raise
    _sys.path.append(_debian)
    import numpy as np

from . import _stagger
from ._errors import Error, NonConvergedWarning, RunError, SceneError
from .plots import plot_sweep

__all__ = ["run", "sweep", "plot_sweep", "Result", "Error", "SceneError", "RunError", "NonConvergedWarning",
           "read_result", "read_sweep"]

_TRANSPORTS = ("ipc", "shm", "tcp", "inproc", "direct")
_MAX_TIMEOUT_MS = 86_400_000  # one day (stagger/cli_checks.hpp kMaxTimeoutMs)


class Result:
    """A run's outputs: the columns of trajectory.csv as numpy arrays, summary.json as a dict.

    t (rows,): time (s); q (rows, nq), v (rows, n): coordinates and velocities, named q_names, v_names as in the
    scene (a rigid body: x y z e0 e1 e2 e3 and vx vy vz w1 w2 w3);
    lam, phi (rows, m): lambda_<row> and phi_<row> of every row of the scene (0 while inactive), named
    row_names; max_abs_phi, cond_s (rows,); passes, active_rows (rows,) integers; events (rows,) the names
    fired at each row ('' none); energy (rows,) or None for scenes that are not conservative; dt (rows - 1,)
    the time between rows (the step h where every step is written; with rtol the output interval, summary
    has h_min_used and h_max_used). columns: every column by its trajectory.csv name. status: the summary's
    status; out_dir, report: where the files are."""

    def __init__(self, out_dir, status, report="", exit_status=0):
        self.out_dir = out_dir
        self.status = status
        self.report = report
        self.exit_status = exit_status
        path = os.path.join(out_dir, "summary.json")
        self.summary = {}
        if os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                self.summary = json.load(f)
        self.columns = {}
        self.events = []
        self._read_trajectory(os.path.join(out_dir, "trajectory.csv"))

    def _read_trajectory(self, path):
        header, rows = [], []
        if os.path.exists(path):
            with open(path, newline="", encoding="utf-8") as f:
                reader = csv.reader(f)
                header = next(reader, [])
                rows = [row for row in reader if len(row) == len(header)]
        for j, name in enumerate(header):
            cells = [row[j] for row in rows]
            if name == "events":
                self.events = cells
            else:
                self.columns[name] = np.array([float(c) for c in cells], dtype=float)
        n = int(self.summary.get("n", 0))
        nq = int(self.summary.get("nq", n))  # a spatial scene: 7 coordinates, 6 velocities per rigid body
        names = [c for c in header if c != "events"]
        self.q_names, self.v_names = names[1:1 + nq], names[1 + nq:1 + nq + n]
        rest = names[1 + nq + n:]
        m = 0
        while m < len(rest) and rest[m].startswith("lambda_"):
            m += 1
        self.row_names = [c[len("lambda_"):] for c in rest[:m]]
        length = len(rows)
        self.t = self.columns.get("t", np.zeros(0))
        self.q = self._block(self.q_names, length)
        self.v = self._block(self.v_names, length)
        self.lam = self._block(["lambda_" + r for r in self.row_names], length)
        self.phi = self._block(["phi_" + r for r in self.row_names], length)
        self.max_abs_phi = self.columns.get("max_abs_phi", np.zeros(length))
        self.cond_s = self.columns.get("cond_s", np.zeros(length))
        self.passes = self.columns.get("passes", np.zeros(length)).astype(np.int64)
        self.active_rows = self.columns.get("active_rows", np.zeros(length)).astype(np.int64)
        self.energy = self.columns.get("energy")
        self.dt = np.diff(self.t)

    def _block(self, names, length):
        if not names:
            return np.zeros((length, 0))
        return np.column_stack([self.columns[c] for c in names])

    def __getitem__(self, name):
        """A column of trajectory.csv by its name ('theta', 'lambda_slider', 'passes', ...)."""
        if name == "events":
            return self.events
        return self.columns[name]

    def __repr__(self):
        return "<stagger.Result %s: %d rows, status %r>" % (self.out_dir, len(self.t), self.status)


def read_result(out_dir):
    """The Result of a run that wrote its files into out_dir (by the command line, say)."""
    summary = os.path.join(out_dir, "summary.json")
    with open(summary, encoding="utf-8") as f:
        status = json.load(f).get("status", "")
    return Result(out_dir, status)


def _scene_argument(scene):
    """(text or path, kind) for _stagger.run: a file (str or os.PathLike, or 'chain:N', 'loop:N',
    'fourbar:N'), a dict in the schema of proto/scene.proto (protobuf's JSON mapping, as a .json scene
    file), or None: the slider-crank built in."""
    if scene is None:
        return "", "embedded"
    if isinstance(scene, dict):
        return json.dumps(scene), "dict"
    if isinstance(scene, (str, os.PathLike)):
        return os.fspath(scene), "file"
    raise TypeError("stagger.run: scene must be a file name, a dict or None, got %s" % type(scene).__name__)


def _check_options(o):
    if o["transport"] not in _TRANSPORTS:
        raise SceneError("--transport: '%s' is not one of %s" % (o["transport"], ", ".join(_TRANSPORTS)), "bad_scene")
    for key, allowed in (("iteration", ("fixed-point", "newton")), ("on_nonconverged", ("warn", "fail"))):
        if o.get(key) is not None and o[key] not in allowed:
            raise SceneError("%s: '%s' is not one of %s" % (key, o[key], ", ".join(allowed)), "bad_scene")
    timeout = o.get("timeout_ms")
    if timeout is not None and not (isinstance(timeout, int) and 1 <= timeout <= _MAX_TIMEOUT_MS):
        raise SceneError("timeout_ms: must be a whole number of milliseconds from 1 to %d, got %r"
                         % (_MAX_TIMEOUT_MS, timeout), "bad_scene")
    subsystems = o.get("subsystems", 0)
    if not (isinstance(subsystems, int) and 0 <= subsystems <= 1024):
        raise SceneError("subsystems: must be a whole number from 0 to 1024, got %r" % (subsystems,), "bad_scene")
    if o.get("extrapolate") not in (None, 0, 2, 3, 4):
        raise SceneError("extrapolate: must be 2, 3 or 4 (0: off), got %r" % (o["extrapolate"],), "bad_scene")
    if o.get("resume") is not None:
        given = [k for k in ("solver", "h", "eps", "tol", "rtol", "atol", "gamma", "alpha", "beta", "max_passes",
                             "predictor", "iteration", "output_interval", "out") if o.get(k) is not None]
        for key in ("extrapolate", "subsystems"):
            if o.get(key):
                given.append(key)
        if given:
            raise SceneError("%s cannot be given with resume: the run continues with the scene and settings it was "
                             "started with (%s/scene.pbtxt); start a new run instead (only end_time may change)"
                             % (given[0], o["resume"]), "bad_scene")


def run(scene=None, *, solver=None, h=None, end_time=None, eps=None, tol=None, rtol=None, atol=None, gamma=None,
        alpha=None, beta=None, max_passes=None, predictor=None, iteration=None, output_interval=None,
        transport="ipc", out=None, reference=None, trace=None, record=False, plot=True, report=True,
        timeout_ms=None, pass_link=True, on_nonconverged="warn", checkpoint_every=0, extrapolate=0, resume=None,
        dynamics_module=None, constraint_module=None, dynamics_endpoint=None, constraint_endpoint=None,
        subsystems=0, check=True):
    """Runs a scene as `coordinator` does and returns its Result.

    scene: a scene file (.pbtxt or .json; 'chain:N', 'loop:N', 'fourbar:N'), a dict in the same schema, or
    None (the slider-crank built in). The keywords are the coordinator's flags (README, "Command line");
    None leaves the scene's value (subsystems: 0 the scene's own, 1 one dynamics module, K a chain in K; docs/scaling.md).
    Raises SceneError for bad input (the command line's exit status 2, its
    message with file:line:col and the field), RunError (with .result) when the run failed and `check`,
    KeyboardInterrupt on Ctrl-C once the module processes are stopped; a run that finished with
    non-converged steps returns with a NonConvergedWarning. The GIL is released while it runs."""
    options = {k: v for k, v in locals().items() if k not in ("scene", "check")}
    options = {k: (os.fspath(v) if isinstance(v, os.PathLike) else v) for k, v in options.items()}
    _check_options(options)
    text, kind = _scene_argument(scene)
    main = threading.current_thread() is threading.main_thread()
    status, out_dir, report_path, exit_status = _stagger.run(text, kind, options, main)
    result = Result(out_dir, status, report_path, exit_status)
    if status.startswith("ok_with_warnings"):
        warnings.warn(status, NonConvergedWarning, stacklevel=2)
    elif status != "ok" and check:
        raise RunError(status, result)
    return result


def sweep(scenes=("scenes/pendulum.pbtxt",), *, solvers=("staggered",), h=None, eps=None, tol=None, rtol=None,
          max_passes=None, predictor=(1,), iterations=("fixed-point",), transports=("direct",), extrapolate=(0,),
          end_time=None, repeat=3, out="results/sweep", reference_dir="tests/reference", report=True,
          dataframe=True):
    """The sweep tool's grid (`sweep --scene ... --constraint-solver ... --step ...`): every combination of
    the lists, `repeat` times, one row each. Returns sweep.csv's rows (written to out/sweep.csv) as a
    pandas DataFrame where pandas is installed (and `dataframe`), else a list of dicts with numbers as
    floats (or ints) and '' for an empty cell. h, eps, tol and max_passes default to 0.01, 1e-8, 1e-10 and
    30, as the tool's; with rtol > 0 those not given are chosen from the tolerance. A single value may be
    given for a list. The work-precision plot: stagger.plot_sweep(rows)."""
    def listed(x, kind):
        if x is None:
            return None
        if isinstance(x, (str, os.PathLike)) or not hasattr(x, "__iter__"):
            x = [x]
        return [os.fspath(v) if isinstance(v, os.PathLike) else kind(v) for v in x]

    options = {"scenes": listed(scenes, str), "solvers": listed(solvers, str), "h": listed(h, float),
               "eps": listed(eps, float), "tol": listed(tol, float), "rtol": listed(rtol, float),
               "max_passes": listed(max_passes, int), "predictor": listed(predictor, int),
               "iterations": listed(iterations, str), "transports": listed(transports, str),
               "extrapolate": listed(extrapolate, int), "end_time": end_time, "repeat": int(repeat),
               "out": os.fspath(out), "reference_dir": os.fspath(reference_dir), "report": bool(report)}
    if options["repeat"] < 1:
        raise SceneError("repeat: must be a whole number from 1 to 1000000, got %d" % options["repeat"], "bad_scene")
    main = threading.current_thread() is threading.main_thread()
    _stagger.sweep(options, main)
    rows = read_sweep(os.path.join(options["out"], "sweep.csv"))
    if dataframe:
        try:
            import pandas
        except ImportError:
            return rows
        return pandas.DataFrame(rows)
    return rows


def _cell(text):
    try:
        number = float(text)
    except ValueError:
        return text
    if number.is_integer() and text.lstrip("-").isdigit():
        return int(text)
    return number


def read_sweep(path):
    """sweep.csv's rows as dicts (numbers as int or float, other cells as text)."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: _cell(v) for k, v in row.items()} for row in csv.DictReader(f)]
