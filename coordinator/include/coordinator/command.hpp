// What the coordinator command line does after it has parsed its flags, as a library: the run, its
// report and the exit status, and the signals that end a run cleanly. The executable (main.cpp) and
// the Python module (python/) both call it, so a run from Python is the command line's run.
#pragma once

#include <csignal>
#include <string>
#include <vector>

#include "coordinator/run.hpp"

namespace stagger::coordinator {

/// A run as the command line ends it.
struct CommandResult {
  Summary summary;
  std::string report_path;  // OUT/report.html, or "" (off, or it could not be written: said on stderr)
  int exit_status = 0;      // 0 ok, 3 ok with warnings, 1 failed, 128 + the signal when interrupted
};

/// The exit status of a finished run (main.cpp's): 0 "ok", 3 "ok_with_warnings: ...", 128 + the signal
/// when a signal stopped it, 1 for any other failure.
int exit_status(const Summary& summary);

/// check_trace, run, then (with `report`) OUT/report.html (report_after_run). Throws stagger::Error only for
/// bad settings found before anything starts (the command line's exit status 2).
CommandResult run_command(const RunOptions& options, bool report);

/// `--resume DIR`: the run's own resolved scene (DIR/scene.pbtxt) and folder; every override but end_time is
/// dropped (the caller refuses the flags that would change the run).
void prepare_resume(RunOptions& options, const std::string& resume_dir);

/// The flags that cannot go with --resume (they would change the run).
const std::vector<std::string>& flags_refused_with_resume();

/// SIGINT, SIGTERM and SIGHUP end the run in progress cleanly (install_interrupt_handlers) while this
/// object lives; the handlers that were there before come back when it goes, and the flag is cleared when
/// it comes. For a program that runs the coordinator among other work (the Python module): afterwards
/// raise_caught() hands the signal that stopped the run to the handler that was there before.
class InterruptScope {
 public:
  InterruptScope();
  ~InterruptScope();
  InterruptScope(const InterruptScope&) = delete;
  InterruptScope& operator=(const InterruptScope&) = delete;
  /// Restores the previous handlers (once) and, if a signal stopped the run, raises it again for them.
  /// Returns that signal, or 0.
  int restore_and_raise();

 private:
  struct sigaction previous_[3];
  bool restored_ = false;
};

}  // namespace stagger::coordinator
