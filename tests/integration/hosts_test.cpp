// Issue 14, across hosts, for real: two network namespaces made by the test (ip netns), joined by a veth pair
// with addresses of the test's own (10.213.X.1 and .2/24). "Host B" runs both modules, bound on its address
// with CURVE; "host A" runs the coordinator, which connects to them over tcp. The test skips, saying why,
// where it lacks the rights (CAP_NET_ADMIN: root, or a user namespace that grants it).
//
// - The same trajectory as the coordinator's own launch over ipc, bit for bit.
// - Host B disappears mid-run (A's end of the link goes down): the run stops within its timeouts naming the
//   module and where it is, with every committed row kept; when the link is back, a new coordinator runs on
//   the same module processes once the dead coordinator's session has ended (Hello.session_timeout_ms).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

using Clock = std::chrono::steady_clock;

const std::string kCrank = source_path("scenes/slider_crank.pbtxt");

std::string ip_tool() {
  for (const char* path : {"/usr/sbin/ip", "/sbin/ip", "/usr/bin/ip", "/bin/ip"}) {
    if (::access(path, X_OK) == 0) return path;
  }
  return "";
}

// The two namespaces and their link; removed (with the veth pair) when this goes.
class TwoHosts {
 public:
  TwoHosts() {
    const std::string id = std::to_string(::getpid());
    a_ = "stg" + id + "a";
    b_ = "stg" + id + "b";
    subnet_ = "10.213." + std::to_string(::getpid() % 250 + 1);
    ip_ = ip_tool();
    if (ip_.empty()) {
      why_not_ = "no ip(8) (Debian's iproute2)";
      return;
    }
    const std::string ip = ip_ + " ";
    const CommandResult r = run_command(
        ip + "netns add " + a_ + " && " + ip + "netns add " + b_ + " && " + ip + "link add " + a_ + " type veth peer name " +
        b_ + " && " + ip + "link set " + a_ + " netns " + a_ + " && " + ip + "link set " + b_ + " netns " + b_ + " && " + ip +
        "-n " + a_ + " addr add " + address_a() + "/24 dev " + a_ + " && " + ip + "-n " + b_ + " addr add " + address_b() +
        "/24 dev " + b_ + " && " + ip + "-n " + a_ + " link set " + a_ + " up && " + ip + "-n " + b_ + " link set " + b_ +
        " up && " + ip + "-n " + a_ + " link set lo up && " + ip + "-n " + b_ + " link set lo up 2>&1");
    if (r.exit_code != 0) why_not_ = "cannot make two network namespaces joined by a veth pair here: " + r.output;
  }
  ~TwoHosts() {
    (void)run_command(ip_ + " netns del " + a_ + " 2>/dev/null; " + ip_ + " netns del " + b_ + " 2>/dev/null; true");
  }
  const std::string& why_not() const { return why_not_; }
  std::string address_a() const { return subnet_ + ".1"; }
  std::string address_b() const { return subnet_ + ".2"; }
  /// A command line run in host A or B.
  std::vector<std::string> in_a(const std::vector<std::string>& args) const { return in(a_, args); }
  std::vector<std::string> in_b(const std::vector<std::string>& args) const { return in(b_, args); }
  std::string shell_in_a(const std::string& command) const { return ip_ + " netns exec " + a_ + " " + command; }
  /// Host B disappears from A (A's end of the link down), and comes back.
  void cut() const { (void)run_command(ip_ + " -n " + a_ + " link set " + a_ + " down"); }
  void mend() const { (void)run_command(ip_ + " -n " + a_ + " link set " + a_ + " up"); }

 private:
  std::vector<std::string> in(const std::string& ns, const std::vector<std::string>& args) const {
    std::vector<std::string> out{ip_, "netns", "exec", ns};
    out.insert(out.end(), args.begin(), args.end());
    return out;
  }
  std::string a_, b_, subnet_, ip_, why_not_;
};

class Process {
 public:
  Process(const std::vector<std::string>& args, std::string log) : log_(std::move(log)), pid_(spawn(args, log_)) {}
  ~Process() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  // The exit status, or -1 if it still runs after `seconds`.
  int wait_exit(double seconds) {
    const auto deadline = Clock::now() + std::chrono::duration<double>(seconds);
    while (Clock::now() < deadline) {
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
  std::string log_;
  pid_t pid_ = -1;
};

// Both modules on host B, bound on its address with CURVE keys made for the test.
struct ModulesOnB {
  ModulesOnB(const TwoHosts& hosts, const std::string& dir) : dir_(dir) {
    for (const char* name : {"dynamics", "constraint", "coordinator"}) {
      const CommandResult r = run_command(bin_path("stagger_keygen") + " " + dir + "/" + name);
      if (r.exit_code != 0) throw std::runtime_error("stagger_keygen: " + r.output);
    }
    dyn = "tcp://" + hosts.address_b() + ":41001";
    con = "tcp://" + hosts.address_b() + ":41002";
    const auto module = [&](const char* program, const std::string& endpoint, const std::string& role) {
      return hosts.in_b({bin_path(program), "--bind", "--idle-timeout-ms", "60000", "--scene", kCrank, "--endpoint", endpoint,
                         "--curve-key", dir + "/" + role + ".key", "--curve-clients", dir + "/coordinator.pub"});
    };
    dynamics.emplace(module("dynamics_module", dyn, "dynamics"), dir + "/dynamics.log");
    constraint.emplace(module("constraint_module", con, "constraint"), dir + "/constraint.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // until both listen
  }
  // The coordinator's command on host A.
  std::string coordinator(const std::string& out, const std::string& args) const {
    return bin_path("coordinator") + " --no-plot --no-report --out " + out + " --scene " + kCrank + " --dynamics-endpoint " +
           dyn + " --constraint-endpoint " + con + " --curve-key " + dir_ + "/coordinator.key --dynamics-public-key " + dir_ +
           "/dynamics.pub --constraint-public-key " + dir_ + "/constraint.pub " + args;
  }
  std::string dir_, dyn, con;
  std::optional<Process> dynamics, constraint;
};

TEST(Hosts, ModulesOnAnotherHostGiveTheLaunchedRunsTrajectory) {
  const TwoHosts hosts;
  if (!hosts.why_not().empty()) GTEST_SKIP() << hosts.why_not();
  const std::string dir = fresh_dir("hosts-same");
  const ModulesOnB modules(hosts, dir);
  const CommandResult r = run_command(hosts.shell_in_a(modules.coordinator(dir + "/run", "--end-time 2 --timeout-ms 5000")));
  ASSERT_EQ(r.exit_code, 0) << r.output << modules.dynamics->log() << modules.constraint->log();
  const Summary s(dir + "/run/summary.json");
  EXPECT_EQ(s.text("transport"), "connect");
  EXPECT_EQ(s.text("pass_link"), "true");  // between the two modules on host B
  const std::string launched = fresh_dir("hosts-launched");
  ASSERT_EQ(run_coordinator("--scene " + kCrank + " --end-time 2 --transport ipc", launched).exit_code, 0);
  EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(launched + "/trajectory.csv"));
}

TEST(Hosts, AHostThatDisappearsStopsTheRunNamingItAndTheNextRunGoesOn) {
  const TwoHosts hosts;
  if (!hosts.why_not().empty()) GTEST_SKIP() << hosts.why_not();
  const std::string dir = fresh_dir("hosts-gone");
  const ModulesOnB modules(hosts, dir);
  // --timeout-ms 1000: the coordinator waits 2 s for a Step on the pass link; the modules' session ends after 3 s.
  const std::string out = dir + "/run";
  Process run(hosts.in_a({"/bin/sh", "-c", modules.coordinator(out, "--end-time 600 --output-interval 0.1 --timeout-ms 1000")}),
              dir + "/run.log");
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (Clock::now() < deadline && slurp(out + "/trajectory.csv").find("\n1,") == std::string::npos) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_TRUE(run.running()) << run.log();
  hosts.cut();
  const auto cut = Clock::now();
  const int status = run.wait_exit(15.0);
  const double took = std::chrono::duration<double>(Clock::now() - cut).count();
  EXPECT_EQ(status, 1) << run.log();
  EXPECT_LE(took, 6.0) << "the 2 s wait for a Step was not bounded";
  const std::string log = run.log();
  EXPECT_NE(log.find("constraint module at " + modules.con + " did not answer Step within 2000 ms"), std::string::npos) << log;
  // Every committed row kept: the summary's steps are the trajectory's last row.
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status").rfind("timeout", 0), 0u) << s.text("status");
  const Csv rows(out + "/trajectory.csv");
  ASSERT_GT(rows.rows(), 10u);
  EXPECT_NEAR(rows.at(rows.rows() - 1, "t"), 0.1 * std::floor(s.number("steps") * 0.01 / 0.1 + 1e-9), 1e-9);
  // The link back: the modules on B still run and, once the dead run's session has ended, serve the next one.
  hosts.mend();
  EXPECT_TRUE(modules.dynamics->running() && modules.constraint->running());
  std::this_thread::sleep_until(cut + std::chrono::milliseconds(3500));
  const CommandResult next = run_command(hosts.shell_in_a(modules.coordinator(dir + "/next", "--end-time 0.5 --timeout-ms 1000")));
  EXPECT_EQ(next.exit_code, 0) << next.output << modules.dynamics->log() << modules.constraint->log();
  EXPECT_NE(modules.constraint->log().find("ended: no request for 3000 ms"), std::string::npos) << modules.constraint->log();
}

}  // namespace
}  // namespace stagger::test
