// Issue 14, across hosts, for real: network namespaces made by the test (ip netns), joined by veth pairs with
// addresses of the test's own (10.(212 + i).X.1 and .2/24). Host 0 runs the coordinator, which connects over
// tcp to modules bound with CURVE on the other hosts. The test skips, saying why, where it lacks the rights
// (CAP_NET_ADMIN: root, or a user namespace that grants it).
//
// - The same trajectory as the coordinator's own launch over ipc, bit for bit.
// - Host B disappears mid-run (A's end of the link goes down): the run stops within its timeouts naming the
//   module and where it is, with every committed row kept; when the link is back, a new coordinator runs on
//   the same module processes once the dead coordinator's session has ended (Hello.session_timeout_ms).
// - A scene split into subsystems with its dynamics modules on two hosts: the one-module trajectory; a lost host
//   named.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <optional>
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

// Network namespaces as hosts: host 0 in the middle, each other host i joined to it by a veth pair of its own
// (host 0 at 10.(212 + i).X.1, host i at 10.(212 + i).X.2); removed, with the pairs, when this goes.
class Hosts {
 public:
  explicit Hosts(int count) : count_(count) {
    const std::string id = std::to_string(::getpid());
    for (int i = 0; i < count; ++i) names_.push_back("stg" + id + static_cast<char>('a' + i));
    x_ = std::to_string(::getpid() % 250 + 1);
    ip_ = ip_tool();
    if (ip_.empty()) {
      why_not_ = "no ip(8) (Debian's iproute2)";
      return;
    }
    const std::string ip = ip_ + " ";
    std::string script = "set -e; ";
    for (const std::string& ns : names_) script += ip + "netns add " + ns + "; " + ip + "-n " + ns + " link set lo up; ";
    for (int i = 1; i < count; ++i) {
      const std::string here = pair_end(i), there = names_[static_cast<std::size_t>(i)];
      script += ip + "link add " + here + " type veth peer name " + there + "; " + ip + "link set " + here + " netns " +
                names_[0] + "; " + ip + "link set " + there + " netns " + there + "; " + ip + "-n " + names_[0] + " addr add " +
                subnet(i) + ".1/24 dev " + here + "; " + ip + "-n " + there + " addr add " + address(i) + "/24 dev " + there +
                "; " + ip + "-n " + names_[0] + " link set " + here + " up; " + ip + "-n " + there + " link set " + there +
                " up; ";
    }
    const CommandResult r = run_command("sh -c '" + script + "' 2>&1");
    if (r.exit_code != 0) why_not_ = "cannot make network namespaces joined by veth pairs here (needs CAP_NET_ADMIN): " + r.output;
  }
  ~Hosts() {
    std::string script;
    for (const std::string& ns : names_) script += ip_ + " netns del " + ns + " 2>/dev/null; ";
    (void)run_command(script + "true");
  }
  const std::string& why_not() const { return why_not_; }
  /// Host i's address (i > 0), as host 0 reaches it.
  std::string address(int i) const { return subnet(i) + ".2"; }
  /// A command line run on host i.
  std::vector<std::string> on(int i, const std::vector<std::string>& args) const {
    std::vector<std::string> out{ip_, "netns", "exec", names_[static_cast<std::size_t>(i)]};
    out.insert(out.end(), args.begin(), args.end());
    return out;
  }
  std::string shell_on(int i, const std::string& command) const {
    return ip_ + " netns exec " + names_[static_cast<std::size_t>(i)] + " " + command;
  }
  /// Host i disappears from host 0 (host 0's end of their link down), and comes back.
  void cut(int i) const { (void)run_command(ip_ + " -n " + names_[0] + " link set " + pair_end(i) + " down"); }
  void mend(int i) const { (void)run_command(ip_ + " -n " + names_[0] + " link set " + pair_end(i) + " up"); }

 private:
  std::string subnet(int i) const { return "10." + std::to_string(212 + i) + "." + x_; }
  std::string pair_end(int i) const { return names_[0] + static_cast<char>('a' + i); }  // host 0's end of pair i
  int count_;
  std::vector<std::string> names_;
  std::string x_, ip_, why_not_;
};

// Waits (up to 30 s) until `csv` has a row starting with `row` ("\n1,": the row at t = 1 s).
bool wait_for_row(const std::string& csv, const std::string& row) {
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (Clock::now() < deadline) {
    if (slurp(csv).find(row) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// Modules bound with CURVE keys made for the test: the constraint module on host `con_host`, dynamics module i
// on host dyn_hosts[i] (one of a scene split into that many subsystems, or the whole scene's).
struct RemoteModules {
  RemoteModules(const Hosts& hosts, const std::string& dir, const std::string& scene, int con_host, const std::vector<int>& dyn_hosts)
      : dir_(dir), scene_(scene) {
    std::vector<std::string> names{"constraint", "coordinator"};
    for (std::size_t i = 0; i < dyn_hosts.size(); ++i) names.push_back("dynamics" + std::to_string(i));
    for (const std::string& name : names) {
      const CommandResult r = run_command(bin_path("stagger_keygen") + " " + dir + "/" + name);
      if (r.exit_code != 0) throw std::runtime_error("stagger_keygen: " + r.output);
    }
    const auto module = [&](int host, const char* program, const std::string& endpoint, const std::string& role) {
      return hosts.on(host, {bin_path(program), "--bind", "--idle-timeout-ms", "60000", "--scene", scene, "--endpoint", endpoint,
                             "--curve-key", dir + "/" + role + ".key", "--curve-clients", dir + "/coordinator.pub"});
    };
    con = "tcp://" + hosts.address(con_host) + ":41000";
    constraint.emplace(module(con_host, "constraint_module", con, "constraint"), dir + "/constraint.log");
    for (std::size_t i = 0; i < dyn_hosts.size(); ++i) {
      dyn.push_back("tcp://" + hosts.address(dyn_hosts[i]) + ":" + std::to_string(41001 + i));
      const std::string role = "dynamics" + std::to_string(i);
      dynamics.push_back(std::make_unique<Background>(module(dyn_hosts[i], "dynamics_module", dyn.back(), role), dir + "/" + role + ".log"));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // until they listen
  }
  // The coordinator's command on host 0.
  std::string coordinator(const std::string& out, const std::string& args) const {
    std::string endpoints, keys;
    for (std::size_t i = 0; i < dyn.size(); ++i) {
      endpoints += (i ? "," : "") + dyn[i];
      keys += (i ? "," : "") + dir_ + "/dynamics" + std::to_string(i) + ".pub";
    }
    return bin_path("coordinator") + " --no-plot --no-report --out " + out + " --scene " + scene_ + " --dynamics-endpoint " +
           endpoints + " --constraint-endpoint " + con + " --curve-key " + dir_ + "/coordinator.key --dynamics-public-key " +
           keys + " --constraint-public-key " + dir_ + "/constraint.pub " + args;
  }
  bool all_running() const {
    bool running = constraint->running();
    for (const auto& d : dynamics) running = running && d->running();
    return running;
  }
  std::string logs() const {
    std::string all = constraint->log();
    for (const auto& d : dynamics) all += d->log();
    return all;
  }
  std::string dir_, scene_, con;
  std::vector<std::string> dyn;
  std::optional<Background> constraint;
  std::vector<std::unique_ptr<Background>> dynamics;
};

TEST(Hosts, ModulesOnAnotherHostGiveTheLaunchedRunsTrajectory) {
  const Hosts hosts(2);
  if (!hosts.why_not().empty()) GTEST_SKIP() << hosts.why_not();
  const std::string dir = fresh_dir("hosts-same");
  const RemoteModules modules(hosts, dir, kCrank, 1, {1});
  const CommandResult r = run_command(hosts.shell_on(0, modules.coordinator(dir + "/run", "--end-time 2 --timeout-ms 5000")));
  ASSERT_EQ(r.exit_code, 0) << r.output << modules.logs();
  const Summary s(dir + "/run/summary.json");
  EXPECT_EQ(s.text("transport"), "connect");
  EXPECT_EQ(s.text("pass_link"), "true");  // between the two modules on host B
  const std::string launched = fresh_dir("hosts-launched");
  ASSERT_EQ(run_coordinator("--scene " + kCrank + " --end-time 2 --transport ipc", launched).exit_code, 0);
  EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(launched + "/trajectory.csv"));
}

TEST(Hosts, AHostThatDisappearsStopsTheRunNamingItAndTheNextRunGoesOn) {
  const Hosts hosts(2);
  if (!hosts.why_not().empty()) GTEST_SKIP() << hosts.why_not();
  const std::string dir = fresh_dir("hosts-gone");
  const RemoteModules modules(hosts, dir, kCrank, 1, {1});
  // --timeout-ms 1000: the coordinator waits 2 s for a Step on the pass link; the modules' session ends after 3 s.
  const std::string out = dir + "/run";
  Background run(hosts.on(0, {"/bin/sh", "-c", modules.coordinator(out, "--end-time 600 --output-interval 0.1 --timeout-ms 1000")}),
              dir + "/run.log");
  EXPECT_TRUE(wait_for_row(out + "/trajectory.csv", "\n1,"));
  ASSERT_TRUE(run.running()) << run.log();
  hosts.cut(1);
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
  hosts.mend(1);
  EXPECT_TRUE(modules.all_running());
  // The session ends 3 s after its last request. That can be later than the cut: a Step the dead coordinator
  // sent just before it reaches the modules when TCP retransmits it after the link is back (measured: about
  // T + 3 s), and the constraint module runs it (its Applies keep the dynamics module's session alive). So
  // the next coordinator tries again every 1.5 s, up to 12 s after the cut; it must get through.
  std::this_thread::sleep_until(cut + std::chrono::milliseconds(3500));
  CommandResult next;
  for (int attempt = 0; attempt < 6; ++attempt) {
    next = run_command(hosts.shell_on(0, modules.coordinator(dir + "/next", "--end-time 0.5 --timeout-ms 1000")));
    if (next.exit_code == 0 || next.output.find("busy: in a session") == std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  }
  EXPECT_EQ(next.exit_code, 0) << next.output << modules.logs();
  EXPECT_LE(std::chrono::duration<double>(Clock::now() - cut).count(), 15.0);
  EXPECT_NE(modules.constraint->log().find("ended: no request for 3000 ms"), std::string::npos) << modules.constraint->log();
}

// One scene in several dynamics processes on several hosts: the crank's two subsystems on hosts 1 and 2, the
// constraint module on host 1, the coordinator on host 0 carrying every pass. The same trajectory as the
// one-module run; then host 2 disappears mid-run: the run stops naming the rod's module and where it is.
TEST(Hosts, SubsystemsOnTwoHostsGiveTheOneModuleTrajectoryAndALostHostIsNamed) {
  const Hosts hosts(3);
  if (!hosts.why_not().empty()) GTEST_SKIP() << hosts.why_not();
  const std::string dir = fresh_dir("hosts-subsystems");
  const std::string scene = source_path("scenes/slider_crank_subsystems.pbtxt");
  const RemoteModules modules(hosts, dir, scene, 1, {1, 2});
  const CommandResult r = run_command(hosts.shell_on(0, modules.coordinator(dir + "/run", "--end-time 2 --timeout-ms 5000")));
  ASSERT_EQ(r.exit_code, 0) << r.output << modules.logs();
  EXPECT_EQ(Summary(dir + "/run/summary.json").raw("subsystems"), "[\"crank\", \"rod\"]");
  const std::string whole = fresh_dir("hosts-subsystems-whole");
  ASSERT_EQ(run_coordinator("--scene " + scene + " --subsystems 1 --end-time 2 --transport direct", whole).exit_code, 0);
  EXPECT_EQ(slurp(dir + "/run/trajectory.csv"), slurp(whole + "/trajectory.csv"));
  // Host 2 (the rod's module) goes away mid-run (new module processes: a bound module ends with its run's Shutdown).
  const std::string again_dir = fresh_dir("hosts-subsystems-2");
  const RemoteModules again(hosts, again_dir, scene, 1, {1, 2});
  const std::string out = again_dir + "/gone";
  Background run(hosts.on(0, {"/bin/sh", "-c", again.coordinator(out, "--end-time 600 --output-interval 0.1 --timeout-ms 1000")}),
              again_dir + "/gone.log");
  EXPECT_TRUE(wait_for_row(out + "/trajectory.csv", "\n1,"));
  ASSERT_TRUE(run.running()) << run.log();
  hosts.cut(2);
  EXPECT_EQ(run.wait_exit(15.0), 1) << run.log();
  const std::string log = run.log();
  EXPECT_NE(log.find("dynamics module of subsystem 'rod' at " + again.dyn[1] + " did not answer"), std::string::npos) << log;
  EXPECT_GT(Csv(out + "/trajectory.csv").rows(), 10u);
  EXPECT_TRUE(again.all_running());
}

}  // namespace
}  // namespace stagger::test
