// The messaging floor against Stagger's cost per pass, measured in one run:
//  - BM_RawRoundTrip/<transport>/<bytes>: a REQ/REP round trip of a payload of Stagger's sizes
//    (a DynPoint of the crank is about 180 bytes) to an echo thread; tcp-curve is tcp with CURVE, as
//    every launched tcp run has it since issue 12 (per-run keys);
//  - BM_StaggerPass/<transport>: the coordinator with both modules (threads for inproc, child
//    processes for ipc and tcp) on the crank, 1 s at h = 0.01, reported per pass (counter
//    us_per_pass) and per step.
// Run: build/bin/messaging_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>
#include <thread>

#include <zmq.hpp>

#include "bench_run.hpp"
#include "scene_io/scene.hpp"
#include "stagger/security.hpp"

namespace {

const char* kTransports[] = {"inproc", "ipc", "tcp", "direct", "tcp-curve"};

void BM_RawRoundTrip(benchmark::State& state) {
  const std::string transport = kTransports[state.range(0)];
  const auto bytes = static_cast<std::size_t>(state.range(1));
  zmq::context_t ctx(1);
  zmq::socket_t req(ctx, zmq::socket_type::req);
  req.set(zmq::sockopt::linger, 0);
  std::string dir;
  std::string endpoint;
  if (transport == "inproc") {
    endpoint = "inproc://bench-echo";
  } else if (transport == "ipc") {
    char tmpl[] = "/tmp/stagger-bench-XXXXXX";
    dir = ::mkdtemp(tmpl);
    endpoint = "ipc://" + dir + "/echo";
  } else {
    endpoint = "tcp://127.0.0.1:*";
  }
  const bool curve = transport == "tcp-curve";
  const stagger::wire::CurveKeyPair server = curve ? stagger::wire::make_key_pair() : stagger::wire::CurveKeyPair{};
  if (curve) stagger::wire::make_curve_client(req, stagger::wire::make_key_pair(), server.public_key);
  req.bind(endpoint);
  endpoint = req.get(zmq::sockopt::last_endpoint);
  std::thread echo([&ctx, endpoint, curve, server] {
    zmq::socket_t rep(ctx, zmq::socket_type::rep);
    rep.set(zmq::sockopt::linger, 0);
    if (curve) stagger::wire::make_curve_server(rep, server, "bench");
    rep.connect(endpoint);
    for (;;) {
      zmq::message_t msg;
      if (!rep.recv(msg)) return;
      const bool stop = msg.size() == 0;
      (void)rep.send(msg, zmq::send_flags::none);
      if (stop) return;
    }
  });
  const std::string payload(bytes, 'x');
  zmq::message_t reply;
  for (auto _ : state) {
    (void)req.send(zmq::buffer(payload), zmq::send_flags::none);
    (void)req.recv(reply);
  }
  (void)req.send(zmq::message_t(), zmq::send_flags::none);
  (void)req.recv(reply);
  echo.join();
  if (!dir.empty()) std::filesystem::remove_all(dir);
  state.SetLabel(transport);
}
BENCHMARK(BM_RawRoundTrip)->ArgsProduct({{0, 1, 2, 4}, {64, 256, 1024}})->Unit(benchmark::kMicrosecond);

void BM_StaggerPass(benchmark::State& state) {
  using namespace stagger;
  coordinator::RunOptions options = bench::options_for(
      scene_model::load_scene_file(std::string(STAGGER_SOURCE_DIR) + "/scenes/slider_crank.pbtxt"),
      kTransports[state.range(0)], "pass");
  options.overrides.end_time = 1.0;
  options.overrides.h = 0.01;
  options.overrides.tol = 1e-10;
  options.overrides.max_passes = 10;
  bench::Totals totals;
  if (!bench::run_all(state, options, totals)) return;
  state.counters["us_per_pass"] = 1e6 * totals.loop_s / totals.passes;
  state.counters["us_per_step"] = 1e6 * totals.loop_s / totals.steps;
  state.counters["passes_per_step"] = totals.passes / totals.steps;
  state.SetLabel(options.transport);
}
BENCHMARK(BM_StaggerPass)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->Iterations(3);

}  // namespace

BENCHMARK_MAIN();
