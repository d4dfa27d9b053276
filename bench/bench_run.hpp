// Shared by the benchmarks: run options for a scene and transport, and the repeated run with its
// totals (the stepping loop's wall time, steps, passes).
#pragma once

#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "coordinator/builtin_modules.hpp"
#include "coordinator/run.hpp"

namespace stagger::bench {

inline coordinator::RunOptions options_for(scene_model::LoadedScene scene, const std::string& transport,
                                           const std::string& name) {
  coordinator::RunOptions options;
  options.scene = std::move(scene);
  options.transport = transport;
  options.plot = false;
  options.progress = false;
  // One folder per scene: a folder that holds another scene's results is refused.
  options.out_dir =
      (std::filesystem::temp_directory_path() / ("stagger-bench-" + name + "-" + options.scene.scene.name() + "-" + transport))
          .string();
  if (transport == "ipc" || transport == "shm" || transport == "tcp") {  // module processes (inproc and direct run the built-in ones)
    options.dynamics_exe = std::string(STAGGER_BIN_DIR) + "/dynamics_module";
    options.constraint_exe = std::string(STAGGER_BIN_DIR) + "/constraint_module";
  }
  coordinator::use_builtin_modules(options);
  return options;
}

struct Totals {
  double loop_s = 0, steps = 0, passes = 0;
};

/// Runs once per benchmark iteration; false (and the benchmark skipped) if a run fails.
inline bool run_all(benchmark::State& state, const coordinator::RunOptions& options, Totals& totals) {
  for (auto _ : state) {
    const coordinator::Summary s = coordinator::run(options);
    if (!coordinator::finished(s.status)) {
      state.SkipWithError(s.status.c_str());
      return false;
    }
    totals.loop_s += s.wall_time_s;
    totals.steps += static_cast<double>(s.steps);
    totals.passes += s.passes_mean * static_cast<double>(s.steps);
  }
  return true;
}

}  // namespace stagger::bench
