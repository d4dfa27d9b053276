// Child processes of the coordinator (the module executables).
#pragma once

#include <sys/types.h>

#include <chrono>
#include <optional>
#include <string>
#include <vector>

namespace stagger::coordinator {

class ChildProcess {
 public:
  /// Starts `argv[0]` with `argv`; the child gets SIGKILL if the coordinator dies.
  /// Throws stagger::Error(peer_failed) if it cannot be started.
  ChildProcess(std::string name, const std::vector<std::string>& argv);
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const { return pid_; }
  const std::string& name() const { return name_; }

  /// If the child has ended: "exited with status N" or "killed by signal N (SIGKILL)".
  [[nodiscard]] std::optional<std::string> ended();
  /// Throws stagger::Error(peer_failed) naming the module, pid and how it ended, if it has.
  void require_alive();
  /// Waits up to `grace` for the child to exit, then kills it. Returns how it ended.
  std::string stop(std::chrono::milliseconds grace);

 private:
  std::string name_;
  pid_t pid_ = -1;
  std::optional<int> status_;
};

}  // namespace stagger::coordinator
