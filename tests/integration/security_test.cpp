// Security: nothing listens off loopback in the clear; with CURVE keys the modules listen on every
// interface, the coordinator reaches them (and they each other, on the pass link) with the keys,
// and a peer without the right key is refused at the handshake, at once and by name.
#include <arpa/inet.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

const std::string kCrank = source_path("scenes/slider_crank.pbtxt");
const std::string kCrankOneSecond = "--scene " + kCrank + " --end-time 1";

// A TCP port free at this moment (the OS's choice, released again).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_ANY);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    ::close(fd);
    throw std::runtime_error("no free tcp port");
  }
  ::close(fd);
  return ntohs(addr.sin_port);
}

// This machine's first IPv4 address that is not loopback, or "" if it has none.
std::string outside_address() {
  ifaddrs* list = nullptr;
  if (::getifaddrs(&list) != 0) return {};
  std::string found;
  for (ifaddrs* a = list; a && found.empty(); a = a->ifa_next) {
    if (!a->ifa_addr || a->ifa_addr->sa_family != AF_INET) continue;
    char text[INET_ADDRSTRLEN];
    const auto* in = reinterpret_cast<sockaddr_in*>(a->ifa_addr);
    if (!::inet_ntop(AF_INET, &in->sin_addr, text, sizeof text)) continue;
    if (std::string(text).rfind("127.", 0) != 0) found = text;
  }
  ::freeifaddrs(list);
  return found;
}

class Keys {
 public:
  explicit Keys(const std::string& dir) : dir_(dir) {
    for (const char* name : {"dynamics", "constraint", "coordinator", "intruder"}) {
      const CommandResult r = run_command(bin_path("stagger_keygen") + " " + dir + "/" + name);
      if (r.exit_code != 0) throw std::runtime_error("stagger_keygen failed: " + r.output);
    }
  }
  std::string operator()(const std::string& file) const { return dir_ + "/" + file; }

 private:
  std::string dir_;
};

std::vector<std::string> module_args(const std::string& program, const std::string& endpoint) {
  return {bin_path(program), "--bind", "--idle-timeout-ms", "20000", "--scene", kCrank, "--endpoint", endpoint};
}

std::vector<std::string> curve_module_args(const std::string& program, const std::string& endpoint, const Keys& keys,
                                           const std::string& role) {
  auto args = module_args(program, endpoint);
  for (const std::string& a : {std::string("--curve-key"), keys(role + ".key"), std::string("--curve-clients"),
                               keys("coordinator.pub")}) {
    args.push_back(a);
  }
  return args;
}

// The coordinator's CURVE flags: its key pair (a file of `keys`) and the two modules' public keys.
std::string coordinator_keys(const Keys& keys, const std::string& own = "coordinator.key",
                             const std::string& dynamics = "dynamics.pub") {
  return " --curve-key " + keys(own) + " --dynamics-public-key " + keys(dynamics) + " --constraint-public-key " +
         keys("constraint.pub");
}

// The two modules, bound with CURVE on every interface at OS-chosen free ports.
struct CurveModules {
  CurveModules(const Keys& keys, const std::string& dir) {
    dyn.emplace(curve_module_args("dynamics_module", "tcp://0.0.0.0:" + std::to_string(dyn_port), keys, "dynamics"),
                dir + "/dyn.log");
    con.emplace(curve_module_args("constraint_module", "tcp://0.0.0.0:" + std::to_string(con_port), keys, "constraint"),
                dir + "/con.log");
  }
  std::string endpoints(const std::string& host) const {
    return " --dynamics-endpoint tcp://" + host + ":" + std::to_string(dyn_port) + " --constraint-endpoint tcp://" +
           host + ":" + std::to_string(con_port);
  }
  int dyn_port = free_port(), con_port = free_port();
  std::optional<Background> dyn, con;
};

// Without CURVE keys neither module listens on every interface, nor on the machine's own address;
// each says why and exits at once (status 2), binding nothing.
TEST(Security, ModuleRefusesToListenOffLoopbackInTheClear) {
  const std::string dir = fresh_dir("sec-refuse");
  std::vector<std::string> endpoints = {"tcp://0.0.0.0:" + std::to_string(free_port()), "tcp://*:" + std::to_string(free_port())};
  if (const std::string outside = outside_address(); !outside.empty()) {
    endpoints.push_back("tcp://" + outside + ":" + std::to_string(free_port()));
  }
  int runs = 0;
  for (const char* program : {"dynamics_module", "constraint_module"}) {
    for (const auto& ep : endpoints) {
      Background module(module_args(program, ep), dir + "/" + program + "-" + std::to_string(runs++) + ".log");
      EXPECT_EQ(module.wait_exit(5.0), 2) << program << " " << ep;
      const std::string log = module.log();
      EXPECT_NE(log.find("refusing to listen on " + ep + ": off loopback a module listens only with CURVE"),
                std::string::npos)
          << log;
    }
  }
  // Half a key setup is refused too.
  const Keys keys(dir);
  auto args = module_args("dynamics_module", "tcp://0.0.0.0:" + std::to_string(free_port()));
  args.push_back("--curve-key");
  args.push_back(keys("dynamics.key"));
  Background half(args, dir + "/half.log");
  EXPECT_EQ(half.wait_exit(5.0), 2);
  EXPECT_NE(half.log().find("--curve-key and --curve-clients go together"), std::string::npos) << half.log();
  EXPECT_EQ(runs, static_cast<int>(2 * endpoints.size()));
}

// The coordinator does not talk in the clear to a module off loopback: it stops before sending
// anything (no connection attempt, no timeout to wait out).
TEST(Security, CoordinatorRefusesToConnectOffLoopbackInTheClear) {
  const std::string out = fresh_dir("sec-clear");
  const auto start = std::chrono::steady_clock::now();
  const CommandResult r = run_coordinator(kCrankOneSecond + " --timeout-ms 20000 --dynamics-endpoint tcp://192.0.2.77:5555 "
                                          "--constraint-endpoint tcp://192.0.2.77:5556", out);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("refusing to connect in the clear to tcp://192.0.2.77:5555"), std::string::npos) << r.output;
  EXPECT_LT(seconds, 2.0);
  // Keys only make sense for modules it connects to.
  const Keys keys(out);
  const CommandResult k = run_coordinator(kCrankOneSecond + " --curve-key " + keys("coordinator.key"), out + "/k");
  EXPECT_NE(k.exit_code, 0);
  EXPECT_NE(k.output.find("are for modules the coordinator connects to"), std::string::npos) << k.output;
}

// Both modules listen with CURVE on every interface; the coordinator connects with its keys,
// through the machine's own address when it has one (off loopback: the pass link is then CURVE
// too, between the modules). The results are those of the run with launched modules, bit for bit.
TEST(Security, CurveRunOffLoopbackMatchesLaunchedRun) {
  const std::string dir = fresh_dir("sec-curve");
  const Keys keys(dir);
  CurveModules modules(keys, dir);
  Background& dyn = *modules.dyn;
  Background& con = *modules.con;
  std::string host = outside_address();
  if (host.empty()) host = "127.0.0.1";  // a machine without a network: loopback still exercises CURVE
  const CommandResult r =
      run_coordinator(kCrankOneSecond + " --timeout-ms 5000" + modules.endpoints(host) + coordinator_keys(keys), dir + "/run");
  ASSERT_EQ(r.exit_code, 0) << r.output << dyn.log() << con.log();
  EXPECT_EQ(dyn.wait_exit(5.0), 0) << dyn.log();  // Shutdown at the end of the run
  EXPECT_EQ(con.wait_exit(5.0), 0) << con.log();
  const Summary s(dir + "/run/summary.json");
  EXPECT_EQ(s.text("transport"), "connect");
  EXPECT_EQ(s.text("pass_link"), "true");
  EXPECT_EQ(s.number("steps"), 100);
  const std::string launched = fresh_dir("sec-launched");
  ASSERT_EQ(run_coordinator(kCrankOneSecond, launched).exit_code, 0);
  EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(launched + "/trajectory.csv"));
}

// Three coordinators without the right key are refused by the same pair of CURVE modules, each
// within 2 s (no timeout waited out), with the reason; the modules log the refused key and then
// serve a coordinator that has the right keys.
TEST(Security, PeerWithoutTheRightKeyIsRefused) {
  const std::string dir = fresh_dir("sec-wrong");
  const Keys keys(dir);
  CurveModules modules(keys, dir);
  Background& dyn = *modules.dyn;
  const int dyn_port = modules.dyn_port;
  const std::string endpoints = " --timeout-ms 10000" + modules.endpoints("127.0.0.1");
  struct Case {
    const char* name;
    std::string keys;
    std::vector<const char*> reasons;  // one of them (which side notices first is a race)
  };
  const std::vector<Case> cases = {
      {"a key the modules do not admit", coordinator_keys(keys, "intruder.key"),
       {"refused by the peer's authenticator (ZAP status 400): this side's CURVE key is not admitted"}},
      {"no CURVE at all", "",
       {"security mechanism mismatch: one side uses CURVE and the other does not", "the peer closed the connection"}},
      {"the wrong server public key", coordinator_keys(keys, "coordinator.key", "constraint.pub"),
       {"the peer closed the connection"}},
  };
  for (const Case& c : cases) {
    const auto start = std::chrono::steady_clock::now();
    const CommandResult r = run_coordinator(kCrankOneSecond + endpoints + c.keys, dir + "/bad");
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_EQ(r.exit_code, 1) << c.name << "\n" << r.output;
    const std::string prefix =
        "handshake: dynamics module: the handshake with tcp://127.0.0.1:" + std::to_string(dyn_port) + " failed: ";
    bool named = false;
    for (const char* reason : c.reasons) named = named || r.output.find(prefix + reason) != std::string::npos;
    EXPECT_TRUE(named) << c.name << "\n" << r.output;
    EXPECT_LT(seconds, 2.0) << c.name;
    EXPECT_EQ(Summary(dir + "/bad/summary.json").number("steps"), 0) << c.name;
  }
  EXPECT_NE(dyn.log().find("dynamics_module: refused a CURVE client from 127.0.0.1"), std::string::npos) << dyn.log();
  // The right keys: the same modules serve the whole run.
  const CommandResult good = run_coordinator(kCrankOneSecond + endpoints + coordinator_keys(keys), dir + "/good");
  ASSERT_EQ(good.exit_code, 0) << good.output << dyn.log();
  EXPECT_EQ(Summary(dir + "/good/summary.json").number("steps"), 100);
  EXPECT_EQ(dyn.wait_exit(5.0), 0);
  EXPECT_NE(dyn.log().find(" client(s) without an admitted key"), std::string::npos) << dyn.log();
}

}  // namespace
}  // namespace stagger::test
