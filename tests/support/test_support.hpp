// Helpers shared by the tests: paths, running the real coordinator, reading its outputs.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace stagger::test {

inline std::string source_path(const std::string& relative) { return std::string(STAGGER_SOURCE_DIR) + "/" + relative; }
inline std::string bin_path(const std::string& program) { return std::string(STAGGER_BIN_DIR) + "/" + program; }

/// The directories fresh_dir made in this test process: removed after the last test if every test
/// passed (a failed test's files stay for a look; its messages name them). Left behind, a suite's
/// folders filled /tmp run after run (19,000 of them, 10 GB here).
class FreshDirs : public ::testing::Environment {
 public:
  static FreshDirs& instance() {
    static FreshDirs* const dirs = [] {
      auto* made = new FreshDirs;
      ::testing::AddGlobalTestEnvironment(made);  // gtest owns it and calls TearDown after the last test
      return made;
    }();
    return *dirs;
  }
  void add(const std::filesystem::path& dir) { dirs_.push_back(dir); }
  void TearDown() override {
    if (!::testing::UnitTest::GetInstance()->Passed()) return;
    std::error_code ec;
    for (const auto& dir : dirs_) std::filesystem::remove_all(dir, ec);
  }

 private:
  std::vector<std::filesystem::path> dirs_;
};

/// A fresh, empty directory under the system temp dir, unique to this test.
inline std::string fresh_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / ("stagger-test-" + std::to_string(::getpid()) + "-" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  FreshDirs::instance().add(dir);
  return dir.string();
}

/// The whole content of a file ("" if it cannot be read).
inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

/// Runs a shell command, capturing its output. The coordinator itself has receive timeouts,
/// so a run always ends; `timeout 120` guards against a bug in the test harness.
inline CommandResult run_command(const std::string& command) {
  CommandResult result;
  FILE* pipe = ::popen(("timeout 300 " + command + " 2>&1").c_str(), "r");
  if (!pipe) throw std::runtime_error("popen failed: " + command);
  char buf[4096];
  while (std::fgets(buf, sizeof buf, pipe)) result.output += buf;
  const int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return result;
}

/// A CSV file with a header row, as columns of doubles.
class Csv {
 public:
  explicit Csv(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::string line;
    std::getline(in, line);
    std::stringstream header(line);
    std::string cell;
    while (std::getline(header, cell, ',')) names_.push_back(cell);
    while (std::getline(in, line)) {
      if (line.empty()) continue;
      std::vector<double> row;
      std::stringstream ss(line);
      while (std::getline(ss, cell, ',')) row.push_back(std::strtod(cell.c_str(), nullptr));
      rows_.push_back(std::move(row));
    }
  }
  std::size_t rows() const { return rows_.size(); }
  int column(const std::string& name) const {
    for (std::size_t i = 0; i < names_.size(); ++i) {
      if (names_[i] == name) return static_cast<int>(i);
    }
    throw std::runtime_error("no column " + name);
  }
  bool has(const std::string& name) const {
    for (const auto& n : names_) {
      if (n == name) return true;
    }
    return false;
  }
  double at(std::size_t row, const std::string& name) const { return rows_.at(row).at(column(name)); }
  const std::vector<std::string>& names() const { return names_; }

 private:
  std::vector<std::string> names_;
  std::vector<std::vector<double>> rows_;
};

/// The flat summary.json the coordinator writes: numbers and strings by key.
class Summary {
 public:
  explicit Summary(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::string line;
    while (std::getline(in, line)) {
      const auto colon = line.find("\": ");
      const auto quote = line.find('"');
      if (colon == std::string::npos || quote == std::string::npos) continue;
      const std::string key = line.substr(quote + 1, colon - quote - 1);
      std::string value = line.substr(colon + 3);
      if (!value.empty() && value.back() == ',') value.pop_back();
      raw_[key] = value;
    }
  }
  double number(const std::string& key) const {
    const std::string& v = raw_.at(key);
    if (v == "null") return std::nan("");
    return std::strtod(v.c_str(), nullptr);
  }
  std::string text(const std::string& key) const {
    std::string v = raw_.at(key);
    if (v.size() >= 2 && v.front() == '"') v = v.substr(1, v.size() - 2);
    return v;
  }
  bool has(const std::string& key) const { return raw_.count(key) != 0; }
  /// The value as written (a list: "[1, 2]").
  const std::string& raw(const std::string& key) const { return raw_.at(key); }

 private:
  std::map<std::string, std::string> raw_;
};

/// Starts a program (args[0] a path) in the background, its stdout and stderr in `log`; its pid.
inline pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (!std::freopen(log.c_str(), "w", stderr)) ::_exit(126);
    ::dup2(::fileno(stderr), STDOUT_FILENO);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return pid;
}

/// A process started by a test (spawn), its stdout and stderr in a log file; killed when this goes.
class Background {
 public:
  Background(const std::vector<std::string>& args, std::string log) : log_(std::move(log)), pid_(spawn(args, log_)) {}
  Background(const Background&) = delete;
  Background& operator=(const Background&) = delete;
  ~Background() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  /// The exit status, or -1 if it is still running after `seconds`.
  int wait_exit(double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < deadline) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1;
  }
  bool running() const { return pid_ > 0 && ::waitpid(pid_, nullptr, WNOHANG) == 0; }
  std::string log() const { return slurp(log_); }

 private:
  std::string log_;  // before pid_: spawn writes to it
  pid_t pid_ = -1;
};

/// Runs the real coordinator (which starts the two module processes) into `out` and returns
/// its exit code and output.
inline CommandResult run_coordinator(const std::string& args, const std::string& out) {
  return run_command(bin_path("coordinator") + " --no-plot --out " + out + " " + args);
}

}  // namespace stagger::test
