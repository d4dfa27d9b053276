// The command line's run as a library (command.hpp).
#include "coordinator/command.hpp"

#include <signal.h>

#include <fstream>

#include "report.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::coordinator {

namespace {

constexpr int kSignals[3] = {SIGINT, SIGTERM, SIGHUP};

}  // namespace

int exit_status(const Summary& summary) {
  if (has_warnings(summary.status)) return 3;
  if (summary.status == "ok") return 0;
  return interrupt_signal() ? 128 + interrupt_signal() : 1;
}

CommandResult run_command(const RunOptions& options, bool report) {
  check_trace(options);  // before anything is written
  CommandResult result;
  result.summary = run(options);
  result.report_path = report_after_run(report, options.scene, result.summary);
  result.exit_status = exit_status(result.summary);
  return result;
}

void prepare_resume(RunOptions& options, const std::string& resume_dir) {
  options.scene = scene_model::load_scene_file(resume_dir + "/scene.pbtxt");
  // The run's split into subsystems (its --subsystems), from its checkpoint; read_checkpoint checks the rest.
  std::ifstream in(resume_dir + "/checkpoint.pb", std::ios::binary);
  wire::Checkpoint checkpoint;
  if (in && checkpoint.ParseFromIstream(&in)) options.subsystems = checkpoint.subsystems();
  const std::optional<double> end_time = options.overrides.end_time;
  options.overrides = Overrides{};
  options.overrides.end_time = end_time;
  options.out_dir = resume_dir;
  options.resume = true;
}

const std::vector<std::string>& flags_refused_with_resume() {
  static const std::vector<std::string> flags{"--scene", "--out", "--constraint-solver", "--gamma", "--alpha",
                                              "--beta", "--eps", "--step", "--tol", "--max-passes", "--predictor",
                                              "--iteration", "--output-interval", "--extrapolate", "--rtol", "--atol",
                                              "--subsystems"};
  return flags;
}

InterruptScope::InterruptScope() {
  clear_interrupt();
  for (int i = 0; i < 3; ++i) sigaction(kSignals[i], nullptr, &previous_[i]);
  install_interrupt_handlers();
}

InterruptScope::~InterruptScope() {
  if (!restored_) {
    for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &previous_[i], nullptr);
  }
}

int InterruptScope::restore_and_raise() {
  if (restored_) return 0;
  for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &previous_[i], nullptr);
  restored_ = true;
  const int signal = interrupt_signal();
  clear_interrupt();
  if (signal != 0) ::raise(signal);
  return signal;
}

}  // namespace stagger::coordinator
