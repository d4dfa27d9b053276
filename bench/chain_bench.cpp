// Scaling: the N-link pendulum chain (scene_model::chain_scene), one run of 20 steps at h = 1e-3,
// and the closed N-bar loop (scene_model::loop_scene, 20 steps at h = 1e-4),
// in-process (transport direct) and, for N >= 1000, over ipc and shm. Counters: us per step, us per link
// per step, passes per step, and the process's peak resident memory after the run (ru_maxrss; the
// sizes run in increasing order, so each peak belongs to the largest N so far).
// BM_ModelSetup/N: building the model of chain:N (what each of the three processes does before it
// answers Hello), counter us_per_link: flat in N when the set-up is linear (issue 12, item 10).
// BM_Chain3dDirect/N: the spatial chain chain3d:N (rigid rods on ball joints), in-process.
// Run: build/bin/chain_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
#include <algorithm>
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include "bench_run.hpp"
#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"

namespace {

void run_chain(benchmark::State& state, const char* transport, bool loop = false, int steps = 20) {
  using namespace stagger;
  const int links = static_cast<int>(state.range(0));
  coordinator::RunOptions options =
      bench::options_for(loop ? scene_model::loop_scene(links) : scene_model::chain_scene(links), transport, "chain");
  if (!loop) {
    options.overrides.end_time = 1e-3 * steps;
    options.overrides.output_interval = options.overrides.end_time;
  }
  bench::Totals totals;
  if (!bench::run_all(state, options, totals)) return;
  rusage usage{};
  ::getrusage(RUSAGE_SELF, &usage);
  state.counters["us_per_step"] = 1e6 * totals.loop_s / totals.steps;
  state.counters["us_per_link_step"] = 1e6 * totals.loop_s / totals.steps / links;
  state.counters["passes_per_step"] = totals.passes / totals.steps;
  state.counters["peak_rss_mb"] = static_cast<double>(usage.ru_maxrss) / 1024.0;
  state.SetLabel(transport);
}

void BM_ChainDirect(benchmark::State& state) { run_chain(state, "direct"); }
void BM_ChainIpc(benchmark::State& state) { run_chain(state, "ipc"); }
void BM_LoopDirect(benchmark::State& state) { run_chain(state, "direct", true); }
void BM_ModelSetup(benchmark::State& state) {
  using namespace stagger;
  const int links = static_cast<int>(state.range(0));
  const scene_model::LoadedScene loaded = scene_model::chain_scene(links);
  const scene_model::SceneDescription description = scene_model::describe(loaded.scene);
  for (auto _ : state) {
    scene_model::Model model(description);
    benchmark::DoNotOptimize(model.n());
  }
  state.counters["us_per_link"] =
      benchmark::Counter(static_cast<double>(links) * 1e-6, benchmark::Counter::kIsIterationInvariantRate |
                                                               benchmark::Counter::kInvert);
}
BENCHMARK(BM_ModelSetup)->RangeMultiplier(10)->Range(1000, 100000)->Unit(benchmark::kMillisecond);

BENCHMARK(BM_ChainDirect)->RangeMultiplier(10)->Range(1, 10000)->Unit(benchmark::kMillisecond)->Iterations(2);
// The closed loop (20 steps at h = 1e-4; at N = 10,000 the fixed point no longer converges: docs/limits.md).
BENCHMARK(BM_LoopDirect)->RangeMultiplier(10)->Range(10, 1000)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_ChainIpc)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond)->Iterations(2);
void BM_ChainShm(benchmark::State& state) { run_chain(state, "shm"); }
BENCHMARK(BM_ChainShm)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond)->Iterations(2);

// The transports' steady cost on the chain (scripts/transport-bench): 200 steps, not 20. The first
// steps of a run over processes cost more than the rest (the modules' first touch of their memory and
// of the segments' pages; measured on chain:1000 over shm, the first two steps take 2.5 ms more than
// in-process), and in 20 steps that start-up is half the figure.
constexpr const char* kSteadyTransports[] = {"direct", "shm", "ipc"};
void BM_ChainSteady(benchmark::State& state) {
  run_chain(state, kSteadyTransports[state.range(1)], false, 200);
}
BENCHMARK(BM_ChainSteady)->ArgsProduct({{1000, 10000}, {0, 1, 2}})->Unit(benchmark::kMillisecond)->Iterations(2);

// The spatial chain (scene_model::chain3d_scene: N rigid rods on ball joints, at its h = min(1e-3, 0.1/N)),
// in-process: us per body per step (issue 13's target: <= 2 us at N = 10,000, and the slope of the cost against
// N <= 1.1 from 100 to 10,000). 50 steps, not the scene's 10: the first step's symbolic work (S's pattern, the
// ordering of its factor) is paid once per run, and 10 steps would count a fifth of it in every step.
void BM_Chain3dDirect(benchmark::State& state) {
  using namespace stagger;
  const int links = static_cast<int>(state.range(0));
  coordinator::RunOptions options = bench::options_for(scene_model::chain3d_scene(links), "direct", "chain3d");
  options.overrides.end_time = 50 * std::min(1e-3, 0.1 / links);
  options.overrides.output_interval = options.overrides.end_time;
  bench::Totals totals;
  if (!bench::run_all(state, options, totals)) return;
  state.counters["us_per_step"] = 1e6 * totals.loop_s / totals.steps;
  state.counters["us_per_body_step"] = 1e6 * totals.loop_s / totals.steps / links;
  state.counters["passes_per_step"] = totals.passes / totals.steps;
  state.SetLabel("direct");
}
BENCHMARK(BM_Chain3dDirect)->RangeMultiplier(10)->Range(10, 10000)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
