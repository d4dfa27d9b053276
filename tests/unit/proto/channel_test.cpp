// The REQ client after a timeout: the call can be retried (the socket is not left mid-cycle), and
// the late reply to the request that timed out is not taken for the next one's. The work a handler
// leaves for after its reply (after_reply) runs once the reply is sent, before the next request.
#include "stagger/channel.hpp"

#include <atomic>
#include <chrono>
#include <future>
#include <string>
#include <thread>

#include <gtest/gtest.h>

namespace stagger::wire {
namespace {

using namespace std::chrono_literals;

// A REP peer that answers its first request only after `delay` and the next 100 ms after that;
// each reply echoes the request's seq in an Ack.
void slow_first_peer(zmq::context_t& ctx, const std::string& endpoint, std::chrono::milliseconds delay, int requests) {
  zmq::socket_t rep(ctx, zmq::socket_type::rep);
  rep.set(zmq::sockopt::linger, 0);
  rep.set(zmq::sockopt::rcvtimeo, 5000);
  rep.connect(endpoint);
  for (int i = 0; i < requests; ++i) {
    zmq::message_t in;
    if (!rep.recv(in)) return;
    Request request;
    ASSERT_TRUE(request.ParseFromArray(in.data(), static_cast<int>(in.size())));
    if (i == 0) std::this_thread::sleep_for(delay);
    Reply reply;
    reply.set_seq(request.seq());
    reply.mutable_ack();
    rep.send(zmq::buffer(reply.SerializeAsString()), zmq::send_flags::none);
    // The late reply then arrives alone: the client must wait on for the next one.
    if (i == 0) std::this_thread::sleep_for(100ms);
  }
}

TEST(Client, RetryAfterTimeoutGetsItsOwnReply) {
  zmq::context_t ctx(1);
  Client client(ctx, "test peer", "tcp://127.0.0.1:*", true, 200ms);
  std::thread peer(slow_first_peer, std::ref(ctx), client.endpoint(), 600ms, 2);
  Request first;
  first.mutable_shutdown();
  EXPECT_FALSE(client.call(first).has_value());  // timed out after 200 ms
  Request second;
  second.mutable_snapshot();
  client.set_timeout(3000ms);
  // Without ZMQ_REQ_RELAXED the send throws (EFSM: the socket still waits for the first reply);
  // without ZMQ_REQ_CORRELATE the late reply of the first (seq 1) would arrive here.
  const std::optional<Reply> reply = client.call(second);
  peer.join();
  ASSERT_TRUE(reply.has_value());
  EXPECT_EQ(reply->seq(), second.seq());
  EXPECT_EQ(second.seq(), 2u);
}

// after_reply (a Step batch over sockets: the next step is computed while the reply travels): the work
// runs after the reply is sent and before the next request is handled. The work waits until the client
// has the first reply, so a loop that ran it before sending would not finish (the client's 3 s timeout).
TEST(Serve, WorkAfterTheReplyRunsOnceItIsSentAndBeforeTheNextRequest) {
  EXPECT_FALSE(after_reply([] {}));  // not serving a socket here: refused, nothing kept
  zmq::context_t ctx(1);
  Client client(ctx, "test module", "tcp://127.0.0.1:*", true, 3000ms);
  std::promise<void> first_reply_read;
  std::shared_future<void> read = first_reply_read.get_future().share();
  std::atomic<int> work_done{0};
  std::atomic<int> done_when_second_handled{-1};
  std::thread module([&ctx, endpoint = client.endpoint(), read, &work_done, &done_when_second_handled] {
    zmq::socket_t rep(ctx, zmq::socket_type::rep);
    rep.set(zmq::sockopt::linger, 0);
    rep.connect(endpoint);
    const Handler handler = [&](const Request& request) {
      Reply reply;
      if (request.has_snapshot()) {
        EXPECT_TRUE(after_reply([read, &work_done] {
          EXPECT_EQ(read.wait_for(3s), std::future_status::ready) << "the work ran before the reply was sent";
          ++work_done;
        }));
      } else {
        done_when_second_handled = work_done.load();
      }
      reply.mutable_ack();
      return reply;
    };
    (void)serve(rep, handler, 5000ms);
  });
  Request first;
  first.mutable_snapshot();
  ASSERT_TRUE(client.call(first).has_value());
  first_reply_read.set_value();
  Request second;
  second.mutable_shutdown();
  ASSERT_TRUE(client.call(second).has_value());
  module.join();
  EXPECT_EQ(work_done.load(), 1);
  EXPECT_EQ(done_when_second_handled.load(), 1);  // the work had run before the next request
}

}  // namespace
}  // namespace stagger::wire
