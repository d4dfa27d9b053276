// The shared-memory data plane (stagger/shm.hpp): a segment of another run, another user or another
// layout is refused; the name can go while the mapping stays; stale segments of a dead coordinator
// are removed; a Client round trip through serve() on a segment, the late reply after a timeout,
// and the liveness check while waiting.
#include "stagger/shm.hpp"

#include <fcntl.h>
#include <linux/futex.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"

namespace stagger::wire {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

bool exists(const std::string& name) { return fs::exists("/dev/shm/" + name); }

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Shm, SegmentOfThisRunOpensAndOthersAreRefused) {
  const std::string name = shm::new_segment_name("test");
  shm::Segment created = shm::Segment::create(name, 2, 1000, 42);
  struct stat st {};
  ASSERT_EQ(::stat(("/dev/shm/" + name).c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  EXPECT_EQ(created.capacity(), 1024u);  // rounded up to whole cache lines
  EXPECT_EQ(created.header().link[0].reply.slots, 1u);
  EXPECT_EQ(created.header().creator_pid, ::getpid());
  {
    shm::Segment opened = shm::Segment::open(name, 42);
    EXPECT_EQ(opened.links(), 2);
    opened.header().server_pid = 7;
  }
  EXPECT_EQ(created.header().server_pid, 7);  // the same memory
  const std::string other_run = error_of([&] { (void)shm::Segment::open(name, 43); });
  EXPECT_NE(other_run.find("belongs to another run"), std::string::npos) << other_run;
  EXPECT_NE(other_run.find("/dev/shm/" + name), std::string::npos) << other_run;

  ::chmod(("/dev/shm/" + name).c_str(), 0644);
  const std::string open_mode = error_of([&] { (void)shm::Segment::open(name, 42); });
  EXPECT_NE(open_mode.find("mode 644"), std::string::npos) << open_mode;
  ::chmod(("/dev/shm/" + name).c_str(), 0600);
  if (::geteuid() == 0) {
    ASSERT_EQ(::chown(("/dev/shm/" + name).c_str(), 12345, 12345), 0);
    const std::string other_user = error_of([&] { (void)shm::Segment::open(name, 42); });
    EXPECT_NE(other_user.find("owned by uid 12345"), std::string::npos) << other_user;
    ASSERT_EQ(::chown(("/dev/shm/" + name).c_str(), 0, 0), 0);
  }
  created.header().version = shm::kLayoutVersion + 1;
  const std::string layout = error_of([&] { (void)shm::Segment::open(name, 42); });
  EXPECT_NE(layout.find("not a Stagger segment of layout 1"), std::string::npos) << layout;
  created.header().version = shm::kLayoutVersion;

  shm::Segment::unlink(name);
  EXPECT_FALSE(exists(name));
  created.header().server_pid = 9;  // still mapped after the name went
  EXPECT_EQ(created.header().server_pid, 9);
  EXPECT_NE(error_of([&] { (void)shm::Segment::open(name, 42); }).find("cannot open"), std::string::npos);
}

TEST(Shm, StaleSegmentsOfADeadCoordinatorAreRemoved) {
  const pid_t child = ::fork();
  if (child == 0) _exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);  // a pid that no longer exists
  const std::string stale = "stagger-" + std::to_string(child) + "-00000000000000aa-dynamics";
  const std::string mine = shm::new_segment_name("test");
  { shm::Segment s = shm::Segment::create(stale, 1, 64, 1); }
  { shm::Segment s = shm::Segment::create(mine, 1, 64, 1); }
  ASSERT_TRUE(exists(stale));
  shm::Segment::remove_stale();
  EXPECT_FALSE(exists(stale));
  EXPECT_TRUE(exists(mine));  // this process lives
  shm::Segment::unlink(mine);
}

// serve() on a segment (the module's loop) and a Client on it (the coordinator's end).
TEST(Shm, ClientAndServeRoundTripThenShutdown) {
  const std::string name = shm::new_segment_name("test");
  auto segment = std::make_shared<shm::Segment>(shm::Segment::create(name, 2, 4096, 5));
  shm::Segment::unlink(name);
  zmq::context_t ctx(1);
  zmq::socket_t rep(ctx, zmq::socket_type::rep);
  rep.bind("inproc://shm-test");
  int handled = 0;
  ServeResult result = ServeResult::idle_timeout;
  std::thread server([&] {
    const Handler handler = [&handled](const Request& r) {
      ++handled;
      Reply reply;
      if (r.has_apply()) {
        for (double f : r.apply().f()) reply.mutable_point()->add_q(2.0 * f);
      } else {
        reply.mutable_ack();
      }
      return reply;
    };
    result = serve(rep, handler, 5000ms, {}, [&] { return segment.get(); });
  });
  for (int link = 0; link < 2; ++link) {
    Client client("module", segment, link, 2000ms);
    for (int i = 0; i < 100; ++i) {
      Request request;
      request.mutable_apply()->add_f(i);
      request.mutable_apply()->add_f(0.1);
      Reply reply;
      ASSERT_TRUE(client.call_into(request, reply));
      ASSERT_EQ(reply.point().q_size(), 2);
      EXPECT_EQ(reply.point().q(0), 2.0 * i);
      EXPECT_EQ(reply.point().q(1), 0.2);
      EXPECT_EQ(reply.seq(), request.seq());
    }
    EXPECT_EQ(client.stats().messages, 200u);
  }
  Client client("module", segment, 0, 2000ms);
  Request shutdown;
  shutdown.mutable_shutdown();
  Reply ack;
  ASSERT_TRUE(client.call_into(shutdown, ack));
  server.join();
  EXPECT_EQ(result, ServeResult::shutdown);
  EXPECT_EQ(handled, 201);
}

// A request answered with several replies (a Step batch): the client reads them one by one; a new
// request cancels the rest, whose stale replies the client drops while it waits for its own.
TEST(Shm, ABatchOfRepliesIsReadInOrderAndCancelledByANewRequest) {
  const std::string name = shm::new_segment_name("test");
  auto segment = std::make_shared<shm::Segment>(shm::Segment::create(name, 1, 4096, 5, 4));
  shm::Segment::unlink(name);
  zmq::context_t ctx(1);
  zmq::socket_t rep(ctx, zmq::socket_type::rep);
  rep.bind("inproc://shm-batch-test");
  int emitted = 0;
  bool saw_cancel = false;
  std::thread server([&] {
    const Handler handler = [&](const Request& r) {
      Reply reply;
      if (r.has_step()) {
        for (int j = 0; j < r.step().count(); ++j) {
          reply.mutable_step_done()->set_passes(j);
          if (j + 1 == r.step().count()) return reply;
          if (!current_emitter()->emit(reply)) break;
          ++emitted;
          std::this_thread::sleep_for(2ms);
        }
        saw_cancel = current_emitter()->cancelled();
        reply.mutable_error()->set_message("cancelled");
      } else {
        reply.mutable_ack();
      }
      return reply;
    };
    (void)serve(rep, handler, 5000ms, {}, [&] { return segment.get(); });
  });
  Client client("module", segment, 0, 2000ms);
  Request step;
  step.mutable_step()->set_count(1000);  // more than the ring of 4 holds: the server waits for room
  Reply reply;
  ASSERT_TRUE(client.call_into(step, reply));
  EXPECT_EQ(reply.step_done().passes(), 0);
  for (int j = 1; j < 10; ++j) {
    ASSERT_TRUE(client.receive_into(step.seq(), reply));
    EXPECT_EQ(reply.step_done().passes(), j);
  }
  Request shutdown;
  shutdown.mutable_shutdown();
  ASSERT_TRUE(client.call_into(shutdown, reply));
  EXPECT_TRUE(reply.has_ack());
  server.join();
  EXPECT_TRUE(saw_cancel);
  EXPECT_LT(emitted, 20);
}

// Nobody serves the segment: the call returns false at its timeout, and the liveness check ran in
// between (a dead peer is named long before the timeout); a check that throws ends the wait at once.
TEST(Shm, WaitIsBoundedAndWatchesThePeer) {
  const std::string name = shm::new_segment_name("test");
  auto segment = std::make_shared<shm::Segment>(shm::Segment::create(name, 1, 4096, 5));
  shm::Segment::unlink(name);
  Client client("module", segment, 0, 300ms);
  int checks = 0;
  client.set_liveness_check([&checks] { ++checks; });
  Request request;
  request.mutable_shutdown();
  Reply reply;
  const auto start = std::chrono::steady_clock::now();
  EXPECT_FALSE(client.call_into(request, reply));
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_GE(s, 0.29);
  EXPECT_LT(s, 1.0);
  EXPECT_GE(checks, 4);  // every 50 ms at most
  client.set_liveness_check([] { throw Error(ErrorCode::peer_failed, "the peer died"); });
  const auto start2 = std::chrono::steady_clock::now();
  EXPECT_THROW((void)client.call_into(request, reply), Error);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start2).count(), 0.2);
}

// The spin's adaptation (shm::SpinPolicy): a wait that slept but ended within the longest spin gets
// the whole spin back (spinning would have caught it; halving it after every sleep could spiral down to
// 1 us, below one round trip, and stay there); a wait longer than the spin halves it; one that ended
// while spinning doubles it. The margins are tenfold, so a loaded machine does not change the outcome.
TEST(Shm, SpinAdaptsToHowLongTheWaitWas) {
  // The spin a policy of `spin` with the spin now `budget` has after a wait its word ends `delay` after.
  const auto budget_after = [](std::chrono::nanoseconds spin, std::chrono::nanoseconds budget,
                               std::chrono::milliseconds delay) {
    std::atomic<std::uint32_t> word{0}, sleepers{0};
    shm::SpinPolicy policy{spin};
    policy.budget = budget;
    std::thread change([&word, delay] {
      std::this_thread::sleep_for(delay);
      word.fetch_add(1);
      ::syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&word), FUTEX_WAKE, 1, nullptr, nullptr, 0);
    });
    EXPECT_TRUE(shm::wait_change(word, sleepers, 0, std::chrono::steady_clock::now() + 10s, policy, {}));
    change.join();
    return policy.budget;
  };
  // Slept (its 1 us of spin ran out at once), woken after ~20 ms, within the spin of 500 ms: restored.
  EXPECT_EQ(budget_after(500ms, 1us, 20ms), std::chrono::nanoseconds(500ms));
  // Slept, woken after ~200 ms, ten times the spin of 20 ms: halved.
  EXPECT_EQ(budget_after(20ms, 4ms, 200ms), std::chrono::nanoseconds(2ms));
  // Ended after ~20 ms while spinning (4 s of spin): doubled, at most the spin of 10 s.
  EXPECT_EQ(budget_after(10s, 4s, 20ms), std::chrono::nanoseconds(8s));
}

// A request larger than the frame is refused before anything is written, naming both sizes.
TEST(Shm, OversizedRequestIsRefused) {
  const std::string name = shm::new_segment_name("test");
  auto segment = std::make_shared<shm::Segment>(shm::Segment::create(name, 1, 64, 5));
  shm::Segment::unlink(name);
  Client client("module", segment, 0, 100ms);
  Request request;
  for (int i = 0; i < 100; ++i) request.mutable_apply()->add_f(i);
  Reply reply;
  const std::string e = error_of([&] { (void)client.call_into(request, reply); });
  EXPECT_NE(e.find("does not fit the 64-byte frame"), std::string::npos) << e;
  EXPECT_EQ(segment->header().link[0].request.seq.load(), 0u);
}

}  // namespace
}  // namespace stagger::wire
