// Issue 12, item 7: loopback tcp is open to every local process, so a launched tcp run admits only its
// own peers (per-run CURVE keys handed over in the run's 0700 folder). A stranger connecting to each
// of the run's tcp ports, as a client sending Apply and Shutdown and as a server waiting for the
// coordinator's requests, gets nothing and changes nothing: the trajectory is the undisturbed run's.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "stagger_proto/messages.pb.h"
#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

const std::string kArgs = "--transport tcp --end-time 60 --output-interval 0.5";

// The loopback tcp ports a process listens on (ss -ltnpH).
std::set<int> listening_ports(long pid) {
  std::set<int> ports;
  FILE* pipe = ::popen("ss -ltnpH 2>/dev/null", "r");
  if (!pipe) return ports;
  char line[1024];
  const std::string tag = "pid=" + std::to_string(pid) + ",";
  while (std::fgets(line, sizeof line, pipe)) {
    const std::string text(line);
    if (text.find(tag) == std::string::npos) continue;
    const auto at = text.find("127.0.0.1:");
    if (at != std::string::npos) ports.insert(std::atoi(text.c_str() + at + 10));
  }
  ::pclose(pipe);
  return ports;
}

std::vector<long> pids_of(const std::string& out) {
  std::ifstream in(out + "/pids");
  std::vector<long> pids;
  std::string role;
  long pid = 0;
  while (in >> role >> pid) pids.push_back(pid);
  return pids;
}

// What a stranger got from one port: replies to its requests, requests sent to it.
struct Probe {
  int replies = 0;
  int requests = 0;
};

Probe probe(zmq::context_t& ctx, int port) {
  Probe got;
  const std::string endpoint = "tcp://127.0.0.1:" + std::to_string(port);
  for (int body = 0; body < 2; ++body) {
    wire::Request request;
    request.set_seq(1);
    if (body == 0) {
      for (int i = 0; i < 3; ++i) request.mutable_apply()->add_f(1e6);
    } else {
      request.mutable_shutdown();
    }
    zmq::socket_t client(ctx, zmq::socket_type::req);
    client.set(zmq::sockopt::linger, 0);
    client.set(zmq::sockopt::sndtimeo, 300);
    client.connect(endpoint);
    if (client.send(zmq::buffer(request.SerializeAsString()), zmq::send_flags::none)) {
      zmq::pollitem_t item{client.handle(), 0, ZMQ_POLLIN, 0};
      if (zmq::poll(&item, 1, std::chrono::milliseconds(300)) > 0) ++got.replies;
    }
  }
  zmq::socket_t server(ctx, zmq::socket_type::rep);  // to be handed the coordinator's requests
  server.set(zmq::sockopt::linger, 0);
  server.connect(endpoint);
  zmq::pollitem_t item{server.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, std::chrono::milliseconds(300)) > 0) ++got.requests;
  return got;
}

TEST(LoopbackPrivacy, StrangersOnTheRunsTcpPortsGetNothingAndChangeNothing) {
  const std::string calm = fresh_dir("privacy-calm");
  ASSERT_EQ(run_coordinator(kArgs, calm).exit_code, 0);

  const std::string out = fresh_dir("privacy-probed");
  const pid_t coordinator = ::fork();
  if (coordinator == 0) {
    const std::string cmd = bin_path("coordinator") + " --no-plot --out " + out + " " + kArgs + " 2>" + out + ".log";
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  // The three processes and their ports (the coordinator's two, the dynamics module's pass link).
  std::vector<long> pids;
  std::set<int> ports;
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (Clock::now() < deadline && (pids.size() < 3 || ports.size() < 3)) {
    pids = pids_of(out);
    ports.clear();
    for (long pid : pids) {
      for (int port : listening_ports(pid)) ports.insert(port);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_EQ(pids.size(), 3u) << "no pids file in " << out;
  ASSERT_GE(ports.size(), 3u) << "the run's tcp ports were not found with ss";
  zmq::context_t ctx(1);
  Probe total;
  for (int port : ports) {
    const Probe got = probe(ctx, port);
    total.replies += got.replies;
    total.requests += got.requests;
  }
  int status = 0;
  const pid_t still = ::waitpid(coordinator, &status, WNOHANG);
  EXPECT_EQ(still, 0) << "the run ended before the probes were done: they proved nothing";
  ::waitpid(coordinator, &status, 0);
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 0) << slurp(out + ".log");
  EXPECT_EQ(total.replies, 0) << "a stranger's Apply or Shutdown was answered";
  EXPECT_EQ(total.requests, 0) << "a stranger was handed the coordinator's requests";
  EXPECT_EQ(slurp(out + "/trajectory.csv"), slurp(calm + "/trajectory.csv"));
  EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok");
  fs::remove_all(out);
  fs::remove(out + ".log");
  fs::remove_all(calm);
}

}  // namespace
}  // namespace stagger::test
