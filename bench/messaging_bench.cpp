// The messaging floor against Stagger's cost per pass, measured in one run:
//  - BM_RawRoundTrip/<transport>/<bytes>: a REQ/REP round trip of a payload of Stagger's sizes
//    (a DynPoint of the crank is about 180 bytes) to an echo thread; tcp-curve is tcp with CURVE, as
//    every launched tcp run has it since issue 12 (per-run keys);
//  - BM_StaggerPass/<transport>: the coordinator with both modules (threads for inproc, child
//    processes for ipc, shm and tcp) on the crank, 20 s at h = 0.01 (2000 steps: the steady cost;
//    the first 100 steps cost more, the segments' pages and the caches are cold), reported per pass
//    (counter us_per_pass) and per step.
//  - BM_ShmRoundTrip/<spin|futex>/<bytes>, BM_PipeRoundTrip: the floor between two processes.
// Run: build/bin/messaging_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <zmq.hpp>

#include "bench_run.hpp"
#include "scene_io/scene.hpp"
#include "stagger/security.hpp"
#include "stagger/shm.hpp"

namespace {

const char* kTransports[] = {"inproc", "ipc", "tcp", "direct", "tcp-curve", "shm"};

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

// The floor of transport shm: a round trip of `bytes` between this process and a forked echo process
// through one link of a segment, with Stagger's own wait (stagger/shm.hpp): spin 50 us then futex
// (range 0 = 0), or the futex alone (range 0 = 1).
void BM_ShmRoundTrip(benchmark::State& state) {
  namespace shm = stagger::wire::shm;
  const bool futex_only = state.range(0) == 1;
  const auto bytes = static_cast<std::uint32_t>(state.range(1));
  const shm::SpinPolicy policy{futex_only ? std::chrono::nanoseconds(0) : shm::SpinPolicy{}.spin};
  const std::string name = shm::new_segment_name("bench");
  shm::Segment segment = shm::Segment::create(name, 1, 4096, 1);
  shm::Segment::unlink(name);
  shm::LinkHeader& link = segment.header().link[0];
  const auto forever = std::chrono::steady_clock::now() + std::chrono::hours(1);
  const pid_t echo = ::fork();
  if (echo == 0) {
    for (;;) {
      const std::uint32_t at = link.request.read.load();
      if (!shm::wait_change(link.request.seq, link.request.sleepers, at, forever, policy, {})) _exit(1);
      const std::uint32_t size = segment.frame_size(link.request, at);
      std::memcpy(segment.frame(link.reply, link.reply.seq.load()), segment.frame(link.request, at), size);
      shm::consume(link.request);
      shm::publish(segment, link.reply, size);
      if (size == 0) _exit(0);
    }
  }
  std::vector<char> payload(bytes, 'x');
  std::vector<char> back(bytes);
  const auto round_trip = [&](std::uint32_t size) {
    std::memcpy(segment.frame(link.request, link.request.seq.load()), payload.data(), size);
    shm::publish(segment, link.request, size);
    const std::uint32_t at = link.reply.read.load();
    (void)shm::wait_change(link.reply.seq, link.reply.sleepers, at, forever, policy, {});
    std::memcpy(back.data(), segment.frame(link.reply, at), segment.frame_size(link.reply, at));
    shm::consume(link.reply);
  };
  for (auto _ : state) round_trip(bytes);
  round_trip(0);
  int status = 0;
  ::waitpid(echo, &status, 0);
  state.SetLabel(futex_only ? "shm-futex" : "shm-spin");
}
BENCHMARK(BM_ShmRoundTrip)->ArgsProduct({{0, 1}, {64, 256, 1024}})->Unit(benchmark::kMicrosecond);

// A pipe pair to a forked echo process: the round trip of the kernel's own wake-up, for the table.
void BM_PipeRoundTrip(benchmark::State& state) {
  const auto bytes = static_cast<std::size_t>(state.range(0));
  int to[2], from[2];
  if (::pipe(to) != 0 || ::pipe(from) != 0) {
    state.SkipWithError("pipe");
    return;
  }
  const pid_t echo = ::fork();
  if (echo == 0) {
    ::close(to[1]);  // else its own write end keeps the read from ever seeing the end
    ::close(from[0]);
    std::vector<char> buf(bytes);
    for (;;) {
      std::size_t got = 0;
      while (got < bytes) {
        const ssize_t r = ::read(to[0], buf.data() + got, bytes - got);
        if (r <= 0) _exit(0);
        got += static_cast<std::size_t>(r);
      }
      if (::write(from[1], buf.data(), bytes) != static_cast<ssize_t>(bytes)) _exit(1);
    }
  }
  ::close(to[0]);
  ::close(from[1]);
  std::vector<char> buf(bytes, 'x');
  for (auto _ : state) {
    if (::write(to[1], buf.data(), bytes) != static_cast<ssize_t>(bytes)) break;
    std::size_t got = 0;
    while (got < bytes) {
      const ssize_t r = ::read(from[0], buf.data() + got, bytes - got);
      if (r <= 0) break;
      got += static_cast<std::size_t>(r);
    }
  }
  ::close(to[1]);
  ::close(from[0]);
  int status = 0;
  ::waitpid(echo, &status, 0);
  state.SetLabel("pipe");
}
BENCHMARK(BM_PipeRoundTrip)->Arg(256)->Unit(benchmark::kMicrosecond);

void BM_StaggerPass(benchmark::State& state) {
  using namespace stagger;
  coordinator::RunOptions options = bench::options_for(
      scene_model::load_scene_file(std::string(STAGGER_SOURCE_DIR) + "/scenes/slider_crank.pbtxt"),
      kTransports[state.range(0)], "pass");
  options.overrides.end_time = 20.0;
  options.overrides.h = 0.01;
  options.overrides.output_interval = 0.1;
  options.overrides.tol = 1e-10;
  options.overrides.max_passes = 10;
  bench::Totals totals;
  if (!bench::run_all(state, options, totals)) return;
  state.counters["us_per_pass"] = 1e6 * totals.loop_s / totals.passes;
  state.counters["us_per_step"] = 1e6 * totals.loop_s / totals.steps;
  state.counters["passes_per_step"] = totals.passes / totals.steps;
  state.SetLabel(options.transport);
}
BENCHMARK(BM_StaggerPass)->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Arg(5)->Unit(benchmark::kMillisecond)->Iterations(3);

// The published long pendulum: 2000 s at h = 0.01 (200,000 steps), in-process and over shm (over ipc
// it takes minutes: docs/performance.md has the figure of issue 11). Counter s: the stepping loop.
void BM_Pendulum2000(benchmark::State& state) {
  using namespace stagger;
  const char* transport = state.range(0) == 0 ? "direct" : "shm";
  coordinator::RunOptions options = bench::options_for(
      scene_model::load_scene_file(std::string(STAGGER_SOURCE_DIR) + "/scenes/pendulum.pbtxt"), transport, "pendulum2000");
  options.overrides.end_time = 2000.0;
  options.overrides.h = 0.01;
  options.overrides.output_interval = 1.0;
  bench::Totals totals;
  if (!bench::run_all(state, options, totals)) return;
  state.counters["loop_s"] = totals.loop_s / static_cast<double>(state.iterations());
  state.counters["us_per_step"] = 1e6 * totals.loop_s / totals.steps;
  state.SetLabel(transport);
}
BENCHMARK(BM_Pendulum2000)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
