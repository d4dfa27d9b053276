// Issue 12, items 7 and 8. Loopback tcp is open to every local process, so a launched tcp run admits
// only its own peers (per-run CURVE keys handed over in the run's 0700 folder): a stranger connecting
// to each of the run's tcp ports, as a client sending Apply and Shutdown and as a server waiting for
// the coordinator's requests, gets nothing and changes nothing. A module bound by the user serves one
// session at a time: a second coordinator, a stranger's Hello or Shutdown are refused with a clear
// reply while the first run goes on undisturbed, and garbage from a client never blocks the next one.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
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
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "stagger/channel.hpp"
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
  EXPECT_TRUE(slurp(out + "/trajectory.csv") == slurp(calm + "/trajectory.csv")) << "the probed run differs";
  EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok");
  fs::remove_all(out);
  fs::remove(out + ".log");
  fs::remove_all(calm);
}

// A free loopback tcp port (bound and released; the module binds it a moment later).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t size = sizeof address;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&address), size) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &size) != 0) {
    ::close(fd);
    return -1;
  }
  ::close(fd);
  return ntohs(address.sin_port);
}

// A raw tcp client that sends bytes and stays connected until it goes.
class Stray {
 public:
  Stray(int port, const std::string& bytes) : fd_(::socket(AF_INET, SOCK_STREAM, 0)) {
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<std::uint16_t>(port));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0) {
      (void)!::write(fd_, bytes.data(), bytes.size());
    }
  }
  ~Stray() { ::close(fd_); }

 private:
  int fd_;
};

int exit_of(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// Both modules bound on free loopback ports of their own.
struct BoundModules {
  explicit BoundModules(const std::string& dir) : dir_(dir) {
    const std::string scene = source_path("scenes/slider_crank.pbtxt");
    dyn_port = free_port();
    con_port = free_port();
    dyn = "tcp://127.0.0.1:" + std::to_string(dyn_port);
    con = "tcp://127.0.0.1:" + std::to_string(con_port);
    pids[0] = spawn({bin_path("dynamics_module"), "--bind", "--idle-timeout-ms", "20000", "--scene", scene, "--endpoint", dyn},
                    dir + "/dynamics.log");
    pids[1] = spawn({bin_path("constraint_module"), "--bind", "--idle-timeout-ms", "20000", "--scene", scene, "--endpoint", con},
                    dir + "/constraint.log");
    // Until both listen.
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    while (Clock::now() < deadline && (listening_ports(pids[0]).empty() || listening_ports(pids[1]).empty())) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  ~BoundModules() {
    for (pid_t pid : pids) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
  }
  std::vector<std::string> coordinator(const std::string& out, const std::string& end_time) const {
    return {bin_path("coordinator"), "--no-plot",   "--out", out, "--end-time", end_time, "--output-interval", "0.5",
            "--dynamics-endpoint",   dyn, "--constraint-endpoint", con, "--timeout-ms", "5000"};
  }
  std::string dir_, dyn, con;
  int dyn_port = -1, con_port = -1;
  pid_t pids[2] = {-1, -1};
};

// A request from a REQ socket of the test's own, without any session; the reply's error ("" none).
std::string stranger_says(zmq::context_t& ctx, const std::string& endpoint, const wire::Request& request) {
  zmq::socket_t socket(ctx, zmq::socket_type::req);
  socket.set(zmq::sockopt::linger, 0);
  socket.connect(endpoint);
  (void)socket.send(zmq::buffer(request.SerializeAsString()), zmq::send_flags::none);
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, std::chrono::milliseconds(5000)) <= 0) return "<no reply within 5 s>";
  zmq::message_t bytes;
  (void)socket.recv(bytes, zmq::recv_flags::dontwait);
  wire::Reply reply;
  if (!reply.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return "<reply does not parse>";
  return reply.has_error() ? reply.error().message() : "";
}

TEST(BoundModules, OneSessionAtATimeOthersAreRefusedAndTheRunGoesOn) {
  const std::string dir = fresh_dir("one-session");
  const std::string calm = dir + "/calm";
  ASSERT_EQ(run_coordinator("--end-time 60 --output-interval 0.5", calm).exit_code, 0);
  BoundModules modules(dir);
  ASSERT_GT(modules.dyn_port, 0);
  const pid_t first = spawn(modules.coordinator(dir + "/first", "60"), dir + "/first.log");
  // Until the first run is stepping (its rows appear).
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (Clock::now() < deadline && slurp(dir + "/first/trajectory.csv").find("\n0.5,") == std::string::npos) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  // A second coordinator on the same modules is refused, naming the first.
  const pid_t second = spawn(modules.coordinator(dir + "/second", "1"), dir + "/second.log");
  EXPECT_NE(exit_of(second), 0);
  const std::string said = slurp(dir + "/second.log");
  EXPECT_NE(said.find("busy: in a session with coordinator pid " + std::to_string(first)), std::string::npos) << said;
  // A stranger's Hello and Shutdown, and garbage on both ports.
  zmq::context_t ctx(1);
  wire::Request hello;
  hello.mutable_hello()->set_protocol_version(wire::kProtocolVersion);
  hello.mutable_hello()->set_expected_role("dynamics");
  EXPECT_NE(stranger_says(ctx, modules.dyn, hello).find("busy: in a session with coordinator pid " + std::to_string(first)),
            std::string::npos);
  wire::Request shutdown;
  shutdown.mutable_shutdown();
  for (const std::string& endpoint : {modules.dyn, modules.con}) {
    EXPECT_NE(stranger_says(ctx, endpoint, shutdown).find("request 'shutdown' refused: it is not of the session"),
              std::string::npos);
  }
  std::mt19937 random(12);
  std::string garbage(4096, '\0');
  for (char& c : garbage) c = static_cast<char>(random());
  Stray stray_dyn(modules.dyn_port, garbage), stray_con(modules.con_port, garbage);
  EXPECT_EQ(::waitpid(first, nullptr, WNOHANG), 0) << "the first run ended before the others tried: nothing was shown";
  EXPECT_EQ(exit_of(first), 0) << slurp(dir + "/first.log");
  EXPECT_TRUE(slurp(dir + "/first/trajectory.csv") == slurp(calm + "/trajectory.csv")) << "the first run was disturbed";
  fs::remove_all(dir);
}

// Issue 14: a coordinator killed mid-run (or whose host went away) must not keep bound modules busy. Its
// session ends after Hello.session_timeout_ms without a request (three of its receive timeouts: 3 s with
// --timeout-ms 1000); until then a second coordinator is refused naming the first, after it the next run
// goes through on the same module processes, and a module says on stderr which session ended and why.
TEST(BoundModules, ASessionWhoseCoordinatorIsGoneEndsAndTheNextOneRuns) {
  const std::string dir = fresh_dir("gone-session");
  BoundModules modules(dir);
  ASSERT_GT(modules.dyn_port, 0);
  const auto command = [&](const std::string& out, const std::string& end_time) {
    std::vector<std::string> c = modules.coordinator(out, end_time);
    c.back() = "1000";  // --timeout-ms 1000: the sessions end after 3 s of silence
    return c;
  };
  const pid_t first = spawn(command(dir + "/first", "600"), dir + "/first.log");
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (Clock::now() < deadline && slurp(dir + "/first/trajectory.csv").find("\n0.5,") == std::string::npos) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ::kill(first, SIGKILL);
  ::waitpid(first, nullptr, 0);
  const auto killed = Clock::now();
  // At once: the session is the dead coordinator's.
  const pid_t second = spawn(command(dir + "/second", "1"), dir + "/second.log");
  EXPECT_NE(exit_of(second), 0);
  EXPECT_NE(slurp(dir + "/second.log").find("busy: in a session with coordinator pid " + std::to_string(first)),
            std::string::npos) << slurp(dir + "/second.log");
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - killed).count(), 3.0) << "too slow to see the busy module";
  // After its 3 s of silence: the next run, on the same processes.
  std::this_thread::sleep_until(killed + std::chrono::milliseconds(3300));
  const pid_t third = spawn(command(dir + "/third", "1"), dir + "/third.log");
  EXPECT_EQ(exit_of(third), 0) << slurp(dir + "/third.log");
  EXPECT_EQ(Summary(dir + "/third/summary.json").text("status"), "ok");
  for (const char* role : {"dynamics", "constraint"}) {
    const std::string log = slurp(dir + "/" + role + ".log");
    EXPECT_NE(log.find(std::string(role) + " module: the session with coordinator pid " + std::to_string(first)),
              std::string::npos) << role << ": " << log;
    EXPECT_NE(log.find("ended: no request for 3000 ms"), std::string::npos) << role << ": " << log;
  }
  for (pid_t pid : modules.pids) EXPECT_EQ(::kill(pid, 0), 0) << "a bound module exited";
  fs::remove_all(dir);
}

TEST(BoundModules, GarbageFromAClientNeverBlocksTheNextOne) {
  const std::string dir = fresh_dir("garbage-first");
  std::mt19937 random(7);
  std::string noise(4096, '\0');
  for (char& c : noise) c = static_cast<char>(random());
  // Random bytes; a ZMTP 3 signature and then noise; a ZMTP 3.0 NULL greeting cut short; a ZMTP 1.0
  // frame announcing more to come.
  const std::string greeting = std::string("\xff\0\0\0\0\0\0\0\x01\x7f\x03\x00NULL", 16) + std::string(16, '\0');
  const std::vector<std::string> kinds = {noise, "\xff" + noise.substr(1), greeting.substr(0, 20),
                                          std::string("\x05\x01more", 6) + noise.substr(0, 100)};
  for (std::size_t i = 0; i < kinds.size(); ++i) {
    BoundModules modules(dir);
    Stray first_dyn(modules.dyn_port, kinds[i]), first_con(modules.con_port, kinds[i]);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const std::string out = dir + "/run" + std::to_string(i);
    const pid_t run = spawn(modules.coordinator(out, "1"), out + ".log");
    EXPECT_EQ(exit_of(run), 0) << "garbage kind " << i << ": " << slurp(out + ".log");
    EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok") << "garbage kind " << i;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace stagger::test
