// _stagger: the coordinator library seen from Python (docs/decisions.md 36). run() is the command line's
// run (coordinator::run_command, with the built-in modules for transports inproc and direct and the built
// executables for the module processes); the package's Python files (python/stagger/) turn its outputs,
// trajectory.csv and summary.json, into numpy arrays and a dict. The GIL is released while a run goes on;
// SIGINT, SIGTERM and SIGHUP end it cleanly as on the command line (coordinator::InterruptScope), and the
// signal is then raised again for Python's own handlers (Ctrl-C: KeyboardInterrupt).
#include <chrono>
#include <csignal>
#include <cstdio>
#include <exception>
#include <optional>
#include <string>
#include <vector>

#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "coordinator/builtin_modules.hpp"
#include "coordinator/command.hpp"
#include "coordinator/run.hpp"
#include "coordinator/sweep.hpp"
#include "stagger_core/error.hpp"

namespace py = pybind11;

namespace {

using namespace stagger;

// A value of the options dict, if it is there and not None.
template <typename T>
std::optional<T> get(const py::dict& d, const char* key) {
  if (!d.contains(key) || d[key].is_none()) return std::nullopt;
  return d[key].cast<T>();
}

template <typename T>
void set(const py::dict& d, const char* key, T& target) {
  if (auto value = get<T>(d, key)) target = *value;
}

// Python's stagger.Error (or its subclass for the code) carrying the message, the code, the step and t.
[[noreturn]] void raise_python(const Error& e) {
  py::object make = py::module_::import("stagger._errors").attr("from_code");
  py::object exc = make(e.what(), std::string(to_string(e.code())), e.step(), e.t());
  PyErr_SetObject(reinterpret_cast<PyObject*>(Py_TYPE(exc.ptr())), exc.ptr());
  throw py::error_already_set();
}

scene_model::LoadedScene load(const std::string& scene, const std::string& kind) {
  if (kind == "file") return scene_model::load_scene_file(scene);
  if (kind == "embedded") return scene_model::embedded_slider_crank();
  return scene_model::parse_scene(scene, "<dict>", "json");  // a dict, as JSON (protobuf's JSON mapping)
}

void read_overrides(const py::dict& o, coordinator::Overrides& v) {
  v.method = get<std::string>(o, "solver");
  v.eps = get<double>(o, "eps");
  v.h = get<double>(o, "h");
  v.end_time = get<double>(o, "end_time");
  v.tol = get<double>(o, "tol");
  v.output_interval = get<double>(o, "output_interval");
  v.gamma = get<double>(o, "gamma");
  v.alpha = get<double>(o, "alpha");
  v.beta = get<double>(o, "beta");
  v.rtol = get<double>(o, "rtol");
  v.atol = get<double>(o, "atol");
  v.max_passes = get<int>(o, "max_passes");
  v.predictor = get<int>(o, "predictor");
  v.iteration = get<std::string>(o, "iteration");
}

coordinator::RunOptions run_options(const py::dict& o) {
  coordinator::RunOptions r;
  read_overrides(o, r.overrides);
  set(o, "transport", r.transport);
  set(o, "out", r.out_dir);
  set(o, "reference", r.reference);
  set(o, "trace", r.trace);
  set(o, "record", r.record);
  set(o, "plot", r.plot);
  set(o, "dynamics_module", r.dynamics_exe);
  set(o, "constraint_module", r.constraint_exe);
  set(o, "dynamics_endpoint", r.dynamics_endpoint);
  set(o, "constraint_endpoint", r.constraint_endpoint);
  set(o, "on_nonconverged", r.on_nonconverged);
  set(o, "checkpoint_every", r.checkpoint_every);
  set(o, "extrapolate", r.extrapolate);
  set(o, "subsystems", r.subsystems);
  if (auto ms = get<long long>(o, "timeout_ms")) r.timeout = std::chrono::milliseconds(*ms);
  if (auto link = get<bool>(o, "pass_link")) r.pass_link = *link;
  r.progress = false;  // a Python caller has its own ways to show progress
  r.module_dir = STAGGER_MODULE_DIR;
  coordinator::use_builtin_modules(r);
  return r;
}

// The run as the command line's: (status, out_dir, report_path, exit_status). Bad input raises
// stagger.Error with the command line's message; a signal is raised again once the modules are stopped.
py::tuple run(const std::string& scene, const std::string& kind, const py::dict& options, bool handle_signals) {
  try {
    coordinator::RunOptions r = run_options(options);
    const bool report = get<bool>(options, "report").value_or(true);
    if (auto resume = get<std::string>(options, "resume")) {
      coordinator::prepare_resume(r, *resume);
    } else {
      r.scene = load(scene, kind);
    }
    coordinator::CommandResult result;
    int signal = 0;
    {
      py::gil_scoped_release release;
      std::optional<coordinator::InterruptScope> scope;
      if (handle_signals) scope.emplace();
      result = coordinator::run_command(r, report);
      if (scope) signal = scope->restore_and_raise();
    }
    if (signal != 0 && PyErr_CheckSignals() != 0) throw py::error_already_set();
    return py::make_tuple(result.summary.status, result.summary.out_dir, result.report_path, result.exit_status);
  } catch (const Error& e) {
    raise_python(e);
  }
}

// The sweep tool's grid (coordinator::run_sweep): writes OUT/sweep.csv (and OUT/report.html; not the gnuplot
// diagrams, matplotlib draws them from the rows) and returns the number of runs; stops between runs at a signal.
int sweep(const py::dict& o, bool handle_signals) {
  coordinator::SweepOptions s;
  set(o, "scenes", s.scenes);
  set(o, "solvers", s.methods);
  set(o, "iterations", s.iterations);
  set(o, "transports", s.transports);
  set(o, "h", s.steps);
  set(o, "eps", s.eps_list);
  set(o, "tol", s.tols);
  set(o, "rtol", s.rtols);
  set(o, "max_passes", s.passes);
  set(o, "predictor", s.predictors);
  set(o, "extrapolate", s.extrapolations);
  s.end_time = get<double>(o, "end_time");
  set(o, "repeat", s.repeat);
  set(o, "out", s.out);
  set(o, "reference_dir", s.reference_dir);
  set(o, "report", s.report);
  s.step_given = get<std::vector<double>>(o, "h").has_value();
  s.eps_given = get<std::vector<double>>(o, "eps").has_value();
  s.tol_given = get<std::vector<double>>(o, "tol").has_value();
  s.passes_given = get<std::vector<int>>(o, "max_passes").has_value();
  try {
    std::size_t runs = 0;
    int signal = 0;
    {
      py::gil_scoped_release release;
      std::optional<coordinator::InterruptScope> scope;
      if (handle_signals) scope.emplace();
      const auto modules = [](coordinator::RunOptions& r) {
        r.module_dir = STAGGER_MODULE_DIR;
        coordinator::use_builtin_modules(r);
      };
      const std::vector<coordinator::SweepRow> rows = coordinator::run_sweep(s, modules, {});
      coordinator::write_sweep_csv(s.out + "/sweep.csv", rows);
      if (s.report) {
        try {
          coordinator::write_sweep_report(s.out);
        } catch (const std::exception& e) {  // as the sweep tool: the CSV stands, the report is a warning
          std::fprintf(stderr, "sweep: warning: no report.html: %s (sweep.csv stands)\n", e.what());
        }
      }
      runs = rows.size();
      if (scope) signal = scope->restore_and_raise();
    }
    if (signal != 0 && PyErr_CheckSignals() != 0) throw py::error_already_set();
    return static_cast<int>(runs);
  } catch (const Error& e) {
    raise_python(e);
  }
}

}  // namespace

PYBIND11_MODULE(_stagger, m) {
  m.doc() = "Stagger's coordinator library (use the package stagger: stagger.run, stagger.sweep)";
  m.def("run", &run, py::arg("scene"), py::arg("kind"), py::arg("options"), py::arg("handle_signals"));
  m.def("sweep", &sweep, py::arg("options"), py::arg("handle_signals"));
  m.attr("module_dir") = STAGGER_MODULE_DIR;
}
