// coordinator: runs a scene through the dynamics and constraint modules and writes the results.
#include <csignal>
#include <cstdio>
#include <exception>
#include <string>

#include <CLI/CLI.hpp>

#include "coordinator/builtin_modules.hpp"
#include "coordinator/run.hpp"
#include "coordinator/command.hpp"
#include "stagger/cli_checks.hpp"
#include "stagger_core/error.hpp"

namespace {

template <typename T>
void optional_option(CLI::App& app, const std::string& flag, std::optional<T>& target, const std::string& help) {
  app.add_option_function<T>(flag, [&target](const T& value) { target = value; }, help);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace stagger;
  CLI::App app{"Stagger coordinator: launches the dynamics and constraint modules, staggers their steps "
               "(Park and Chiou 1988) and writes trajectory.csv, summary.json and constraint_violation.png.",
               "coordinator"};
  std::string scene_file, reference;
  coordinator::RunOptions options;
  int timeout_ms = 10000;
  bool no_plot = false;
  app.add_option("--scene", scene_file, "scene file (.pbtxt or .json); default: the slider-crank built in");
  optional_option(app, "--constraint-solver", options.overrides.method,
                  "staggered | staggered-position | staggered-projected | baumgarte | baumgarte2 | penalty | "
                  "augmented-lagrangian (or any name a --constraint-module understands)");
  optional_option(app, "--gamma", options.overrides.gamma, "Baumgarte gain gamma (1/s), Eq. (14)/(19)");
  optional_option(app, "--alpha", options.overrides.alpha, "second-order Baumgarte alpha (1/s)");
  optional_option(app, "--beta", options.overrides.beta, "second-order Baumgarte beta (1/s)");
  optional_option(app, "--eps", options.overrides.eps, "penalty parameter eps (>= 0)");
  optional_option(app, "--step", options.overrides.h, "time step h (s)");
  optional_option(app, "--end-time", options.overrides.end_time, "end time T (s)");
  optional_option(app, "--tol", options.overrides.tol, "pass tolerance on max |Phi^(k) - Phi^(k-1)|");
  optional_option(app, "--rtol", options.overrides.rtol,
                  "error-controlled steps: relative tolerance on the local error of q (the first step is --step; "
                  "docs/method.md 5.10); rows at --output-interval by Hermite interpolation");
  optional_option(app, "--atol", options.overrides.atol, "with --rtol: absolute tolerance on q (default: rtol)");
  optional_option(app, "--max-passes", options.overrides.max_passes, "passes per step (1 = no iteration)");
  optional_option(app, "--predictor", options.overrides.predictor, "predictor 0..3 (METHOD.md section 1)");
  app.add_option_function<std::string>(
         "--iteration", [&options](const std::string& v) { options.overrides.iteration = v; },
         "fixed-point (block Gauss-Seidel between the modules) | newton (on the interface force, FD Jacobian)")
      ->check(CLI::IsMember({"fixed-point", "newton"}));
  optional_option(app, "--output-interval", options.overrides.output_interval, "time between trajectory rows (s)");
  app.add_option("--transport", options.transport,
                 "ipc (private directory) | shm (shared memory after an ipc handshake: the fastest between processes on "
                 "one host) | tcp (127.0.0.1) | inproc (threads) | direct (calls, no sockets)")
      ->check(CLI::IsMember({"ipc", "shm", "tcp", "inproc", "direct"}));
  app.add_option("--out", options.out_dir, "output directory (default results/<scene>-<method>)");
  app.add_option("--reference", options.reference, "reference trajectory CSV for the error (columns t and q names)");
  app.add_flag("--record", options.record,
               "write every exchanged message to OUT/messages.rec (replay a module with its --replay)");
  app.add_option("--trace", options.trace, "write every exchanged message (module, step, type, body bytes) to this CSV");
  app.add_option("--timeout-ms", timeout_ms, "receive timeout for every message (1 ms to 1 day)")
      ->check(wire::whole_number(1, wire::kMaxTimeoutMs, "milliseconds"));
  app.add_option("--dynamics-module", options.dynamics_exe, "dynamics module executable");
  app.add_option("--constraint-module", options.constraint_exe, "constraint module executable");
  app.add_option("--dynamics-endpoint", options.dynamics_endpoint,
                 "connect to a running dynamics module (bound there); a scene split into subsystems: one endpoint per "
                 "subsystem, in order, separated by commas");
  app.add_option("--constraint-endpoint", options.constraint_endpoint, "connect to a running constraint module");
  app.add_option("--curve-key", options.curve_key,
                 "CURVE with the modules connected to: this coordinator's key pair (stagger_keygen NAME -> NAME.key); "
                 "required for endpoints off loopback");
  app.add_option("--dynamics-public-key", options.dynamics_public_key,
                 "CURVE: the dynamics module's public key file (subsystems: one for all, or one per endpoint, comma-separated)");
  app.add_option("--constraint-public-key", options.constraint_public_key, "CURVE: the constraint module's public key file");
  app.add_flag("--no-plot", no_plot, "do not draw constraint_violation.png");
  bool report = true;
  app.add_flag("--report,!--no-report", report,
               "write OUT/report.html (default): the mechanism animated with its plots, one file that opens offline");
  app.add_option("--extrapolate", options.extrapolate,
                 "Richardson extrapolation over L = 2..4 runs at h, h/2, ... (Romberg; order 2L for smooth solutions; "
                 "2: (4 y_{h/2} - y_h)/3); the runs in OUT/h, OUT/h2, ... With --rtol: local extrapolation (each step taken "
                 "in 1, 2, ..., L substeps, combined: order 2L; docs/method.md 5.10)")
      ->check(CLI::Range(2, 4));
  app.add_option("--subsystems", options.subsystems,
                 "one dynamics module per subsystem (docs/scaling.md): 0 the scene's bodies' `subsystem` fields (default), "
                 "1 one module for the whole scene, K > 1 a scene without them split into K groups of consecutive bodies")
      ->check(CLI::Range(0, 1024));
  std::string resume_dir;
  std::string pass_link = "on";
  app.add_option("--pass-link", pass_link,
                 "on: the constraint module exchanges each pass with the dynamics module directly (one round trip "
                 "per pass; ipc, tcp, inproc, fixed point); off: every pass goes through the coordinator")
      ->check(CLI::IsMember({"on", "off"}));
  app.add_option("--on-nonconverged", options.on_nonconverged,
                 "a step whose passes do not reach tol within max_passes: warn (default: the run goes on and ends "
                 "with status ok_with_warnings and exit status 3) | fail (the run stops at that step, exit status 1)")
      ->check(CLI::IsMember({"warn", "fail"}));
  app.add_option("--checkpoint-every", options.checkpoint_every,
                 "write the state of all three processes to OUT/checkpoint.pb every N steps (0: never)")
      ->check(wire::whole_number(0, 1'000'000'000'000, "steps"));
  app.add_option("--resume", resume_dir, "continue the run in DIR from its last checkpoint (bit-identical), with the scene and settings it was "
                 "started with; --end-time may move its end");
  CLI11_PARSE(app, argc, argv);

  options.timeout = std::chrono::milliseconds(timeout_ms);
  options.pass_link = pass_link == "on";
  options.plot = !no_plot;
  coordinator::use_builtin_modules(options);
  coordinator::install_interrupt_handlers();
  std::signal(SIGXFSZ, SIG_IGN);  // a file size limit: write fails with EFBIG and the run says so
  try {
    if (!resume_dir.empty()) {
      // The run's own resolved scene; its settings, not the command line's, define the run: a flag that
      // would change them is refused, --end-time moves the end.
      for (const std::string& flag : coordinator::flags_refused_with_resume()) {
        if (app.count(flag) != 0) {
          throw Error(ErrorCode::bad_scene, flag + " cannot be given with --resume: the run continues with "
                                            "the scene and settings it was started with (" + resume_dir +
                                            "/scene.pbtxt); start a new run instead (only --end-time may change)");
        }
      }
      coordinator::prepare_resume(options, resume_dir);
    } else {
      options.scene = scene_file.empty() ? scene_model::embedded_slider_crank() : scene_model::load_scene_file(scene_file);
    }
    const coordinator::CommandResult result = coordinator::run_command(options, report);
    const coordinator::Summary& s = result.summary;
    const std::string& report_path = result.report_path;
    std::fprintf(stderr, "%s %s (%s): %lld steps, max|Phi| %.3g, passes %.2f (max %d), %.3f s, %llu messages -> %s\n",
                 s.scene.c_str(), s.method.c_str(), s.transport.c_str(), static_cast<long long>(s.steps),
                 s.max_constraint_violation, s.passes_mean, s.passes_max, s.wall_time_s,
                 static_cast<unsigned long long>(s.messages), s.out_dir.c_str());
    if (coordinator::has_warnings(s.status)) {
      std::fprintf(stderr, "coordinator: run finished with warnings: %s\n", s.status.c_str());
      return result.exit_status;
    }
    if (s.status != "ok") {
      std::fprintf(stderr, "coordinator: run %s: %s\n", coordinator::interrupt_signal() ? "interrupted" : "failed",
                   s.status.c_str());
      return result.exit_status;
    }
    std::fprintf(stderr, "  results: %s/trajectory.csv, %s/summary.json\n  plot: %s\n", s.out_dir.c_str(),
                 s.out_dir.c_str(), s.plot.c_str());
    if (!report_path.empty()) std::fprintf(stderr, "  report: %s\n", report_path.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "coordinator: %s\n", e.what());
    return 2;
  }
}
