#include "stagger/channel.hpp"

#include <algorithm>

#include "stagger_core/error.hpp"

namespace stagger {

namespace wire {

Client::Client(zmq::context_t& ctx, std::string name, const std::string& endpoint, bool bind,
               std::chrono::milliseconds timeout, const std::optional<CurveClient>& curve)
    : socket_(ctx, zmq::socket_type::req), name_(std::move(name)), timeout_(timeout) {
  socket_.set(zmq::sockopt::linger, 0);
  socket_.set(zmq::sockopt::sndtimeo, static_cast<int>(timeout.count()));
  // After a timeout the request is abandoned and the socket can send the next one: ZeroMQ's own
  // form of the zguide's Lazy Pirate (ZMQ_REQ_RELAXED), and a late reply to the abandoned request
  // is dropped, not taken for the next one's (ZMQ_REQ_CORRELATE; the seq check below too).
  socket_.set(zmq::sockopt::req_relaxed, 1);
  socket_.set(zmq::sockopt::req_correlate, 1);
  // CURVE on a bound socket too (a tcp launch with per-run keys): a peer without the module's secret
  // key never completes the handshake, so it is never sent a request. No handshake monitor there: a
  // stranger's failed handshake must not end the run.
  if (curve) make_curve_client(socket_, curve->key, curve->server_public_key);
  if (bind) {
    socket_.bind(endpoint);
    endpoint_ = socket_.get(zmq::sockopt::last_endpoint);
  } else {
    if (endpoint.rfind("inproc://", 0) != 0) monitor_ = std::make_unique<HandshakeMonitor>(ctx, socket_);
    socket_.connect(endpoint);
    endpoint_ = endpoint;
  }
}

Client::Client(std::string name, InPlaceHandler handler)
    : direct_(std::move(handler)), name_(std::move(name)), endpoint_("direct"), timeout_(0) {}

Client::Client(std::string name, std::shared_ptr<shm::Segment> segment, int link, std::chrono::milliseconds timeout,
               shm::SpinPolicy policy)
    : name_(std::move(name)), endpoint_("shm://" + segment->name()), timeout_(timeout) {
  attach_shm(std::move(segment), link, policy);
}

void Client::attach_shm(std::shared_ptr<shm::Segment> segment, int link, shm::SpinPolicy policy) {
  if (link < 0 || link >= segment->links()) {
    throw Error(ErrorCode::handshake, name_ + ": shared memory " + segment->name() + " has no link " + std::to_string(link));
  }
  segment_ = std::move(segment);
  link_ = link;
  policy_ = policy;
}

void Client::tick() {
  if (liveness_) liveness_();
  if (monitor_) {
    if (const std::string failure = monitor_->failure(); !failure.empty()) {
      throw Error(ErrorCode::handshake, name_ + ": " + failure);
    }
  }
}

bool Client::call_shm(Request& request, Reply& reply) {
  const auto deadline = std::chrono::steady_clock::now() + timeout_;
  return send_shm(request, deadline) && receive_shm(request.seq(), reply, deadline);
}

bool Client::send_shm(Request& request, std::chrono::steady_clock::time_point deadline) {
  shm::SegmentHeader& header = segment_->header();
  shm::LinkHeader& link = header.link[link_];
  const std::size_t size = request.ByteSizeLong();
  if (size > segment_->capacity()) {
    throw Error(ErrorCode::bad_message, name_ + ": request of " + std::to_string(size) + " bytes does not fit the " +
                                            std::to_string(segment_->capacity()) + "-byte frame of shared memory " +
                                            segment_->name());
  }
  const auto check = [this] {
    tick();
    return true;
  };
  // The module has not taken the last request yet (only after a timeout): wait for it, bounded.
  if (!shm::wait_room(link.request, deadline, policy_, check)) return false;
  const std::uint32_t index = link.request.seq.load(std::memory_order_relaxed);
  request.SerializeWithCachedSizesToArray(segment_->frame(link.request, index));
  shm::publish(*segment_, link.request, static_cast<std::uint32_t>(size));
  shm::ring(header);
  stats_.messages += 1;
  stats_.bytes += size;
  return true;
}

bool Client::receive_shm(std::uint64_t seq, Reply& reply, std::chrono::steady_clock::time_point deadline) {
  shm::LinkHeader& link = segment_->header().link[link_];
  for (;;) {
    const std::uint32_t index = link.reply.read.load(std::memory_order_relaxed);
    if (!shm::wait_change(link.reply.seq, link.reply.sleepers, index, deadline, policy_, [this] {
          tick();
          return true;
        })) {
      return false;
    }
    const std::uint32_t in = segment_->frame_size(link.reply, index);
    const bool parsed = in <= segment_->capacity() &&
                        reply.ParseFromArray(segment_->frame(link.reply, index), static_cast<int>(in));
    shm::consume(link.reply);
    if (!parsed) {
      throw Error(ErrorCode::bad_message, name_ + ": reply of " + std::to_string(in) +
                                              " bytes does not parse as stagger.wire.Reply (shared memory)");
    }
    stats_.messages += 1;
    stats_.bytes += in;
    if (reply.seq() == seq) return true;
    // A late reply to a request abandoned after its timeout, or a step of a batch that was cancelled:
    // wait on for this request's own.
  }
}

bool Client::receive_into(std::uint64_t seq, Reply& reply) {
  if (!segment_) throw Error(ErrorCode::bad_message, name_ + ": more replies to one request need transport shm");
  return receive_shm(seq, reply, std::chrono::steady_clock::now() + timeout_);
}

bool Client::wait_for(short events, std::chrono::steady_clock::time_point deadline) {
  zmq::pollitem_t item{socket_.handle(), 0, events, 0};
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    // Poll in slices so that a dead peer process is noticed long before the timeout.
    if (zmq::poll(&item, 1, std::min(left, std::chrono::milliseconds(50))) > 0) return true;
    tick();
  }
}

std::optional<Reply> Client::call(Request& request) {
  Reply reply;
  if (!call_into(request, reply)) return std::nullopt;
  return reply;
}

bool Client::call_into(Request& request, Reply& reply) {
  if (segment_) {
    request.set_seq(++seq_);
    if (session_ != 0) request.set_session(session_);
    return call_shm(request, reply);
  }
  return send(request, reply) && receive(request, reply);
}

bool Client::send(Request& request, Reply& reply) {
  request.set_seq(++seq_);
  if (session_ != 0) request.set_session(session_);
  if (segment_) return send_shm(request, std::chrono::steady_clock::now() + timeout_);
  if (direct_) {
    handle_request_into(direct_, request, reply);
    stats_.messages += 2;
    stats_.bytes += request.ByteSizeLong() + reply.ByteSizeLong();
    return true;
  }
  const std::string out = request.SerializeAsString();
  const auto deadline = std::chrono::steady_clock::now() + timeout_;
  // A REQ socket without a connected peer cannot send: wait for one, watching the peer process.
  if (!wait_for(ZMQ_POLLOUT, deadline)) return false;
  if (!socket_.send(zmq::buffer(out), zmq::send_flags::dontwait)) return false;
  stats_.messages += 1;
  stats_.bytes += out.size();
  return true;
}

bool Client::receive(const Request& request, Reply& reply) {
  if (direct_) return true;  // answered in send()
  if (segment_) return receive_shm(request.seq(), reply, std::chrono::steady_clock::now() + timeout_);
  const auto deadline = std::chrono::steady_clock::now() + timeout_;
  zmq::message_t in;
  for (;;) {
    if (!wait_for(ZMQ_POLLIN, deadline)) return false;
    if (socket_.recv(in, zmq::recv_flags::dontwait)) break;
    // Readable, yet nothing to receive: the late reply to an abandoned request, dropped by
    // ZMQ_REQ_CORRELATE. Wait on for this request's own.
  }
  stats_.messages += 1;
  stats_.bytes += in.size();
  if (!reply.ParseFromArray(in.data(), static_cast<int>(in.size()))) {
    throw Error(ErrorCode::bad_message, name_ + ": reply of " + std::to_string(in.size()) +
                                            " bytes does not parse as stagger.wire.Reply");
  }
  if (reply.seq() != request.seq()) {
    throw Error(ErrorCode::bad_message, name_ + ": reply seq " + std::to_string(reply.seq()) +
                                            ", expected " + std::to_string(request.seq()));
  }
  return true;
}

}  // namespace wire
}  // namespace stagger
