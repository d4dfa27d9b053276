// Scaling: the N-link pendulum chain (scene_model::chain_scene), one run of 20 steps at h = 1e-3,
// and the closed N-bar loop (scene_model::loop_scene, 20 steps at h = 1e-4),
// in-process (transport direct) and, for N >= 1000, over ipc. Counters: us per step, us per link
// per step, passes per step, and the process's peak resident memory after the run (ru_maxrss; the
// sizes run in increasing order, so each peak belongs to the largest N so far).
// Run: build/bin/chain_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <filesystem>
#include <string>

#include "constraint_module/server.hpp"
#include "coordinator/run.hpp"
#include "dynamics_module/server.hpp"
#include "scene_model/scene.hpp"

namespace {

void run_chain(benchmark::State& state, const char* transport, bool loop = false) {
  using namespace stagger;
  const int links = static_cast<int>(state.range(0));
  coordinator::RunOptions options;
  options.scene = loop ? scene_model::loop_scene(links) : scene_model::chain_scene(links);
  options.transport = transport;
  if (!loop) {
    options.overrides.end_time = 0.02;
    options.overrides.output_interval = 0.02;
  }
  options.plot = false;
  options.progress = false;
  options.out_dir = (std::filesystem::temp_directory_path() / ("stagger-bench-chain-" + std::string(transport))).string();
  options.dynamics_exe = std::string(STAGGER_BIN_DIR) + "/dynamics_module";
  options.constraint_exe = std::string(STAGGER_BIN_DIR) + "/constraint_module";
  options.direct_dynamics = dynamics::make_handler;
  options.direct_constraint = constraint::make_handler;
  double loop_s = 0, steps = 0, passes = 0;
  for (auto _ : state) {
    const coordinator::Summary s = coordinator::run(options);
    if (s.status != "ok") {
      state.SkipWithError(s.status.c_str());
      return;
    }
    loop_s += s.wall_time_s;
    steps += static_cast<double>(s.steps);
    passes += s.passes_mean * static_cast<double>(s.steps);
  }
  rusage usage{};
  ::getrusage(RUSAGE_SELF, &usage);
  state.counters["us_per_step"] = 1e6 * loop_s / steps;
  state.counters["us_per_link_step"] = 1e6 * loop_s / steps / links;
  state.counters["passes_per_step"] = passes / steps;
  state.counters["peak_rss_mb"] = static_cast<double>(usage.ru_maxrss) / 1024.0;
  state.SetLabel(transport);
}

void BM_ChainDirect(benchmark::State& state) { run_chain(state, "direct"); }
void BM_ChainIpc(benchmark::State& state) { run_chain(state, "ipc"); }
void BM_LoopDirect(benchmark::State& state) { run_chain(state, "direct", true); }
BENCHMARK(BM_ChainDirect)->RangeMultiplier(10)->Range(1, 10000)->Unit(benchmark::kMillisecond)->Iterations(2);
// The closed loop (20 steps at h = 1e-4; at N = 10,000 the fixed point no longer converges: docs/limits.md).
BENCHMARK(BM_LoopDirect)->RangeMultiplier(10)->Range(10, 1000)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_ChainIpc)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
