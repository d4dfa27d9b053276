// The shared-memory data plane (--transport shm; docs/protocol.md "Shared memory", decision 33).
//
// A segment belongs to one module of one run: the coordinator creates it (shm_open O_CREAT|O_EXCL,
// mode 0600, a random name and a random 64-bit token), tells the module its name and token in the
// Hello, and unlinks the name as soon as every process of the run has mapped it, so no crash leaves
// it behind. It holds the module's doorbell and one link per client of that module (the coordinator;
// for the dynamics module also the constraint module's pass link). A link is two mailboxes, the
// request and the reply, each a frame of at most `capacity` bytes behind a sequence word.
//
// A frame is one serialized stagger.wire.Request or Reply, exactly the bytes ZeroMQ would carry.
// Writing: the payload, its size, then seq += 1 (release) and a futex wake if a reader sleeps.
// Waiting: spin on seq for a short time (a pass on the other side is usually shorter than a
// sleep), then FUTEX_WAIT in slices of at most 50 ms, between which the caller's liveness check
// runs (a dead peer process is named long before the timeout), until the deadline.
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

namespace stagger::wire::shm {

/// The layout's version (SegmentHeader.version): a segment of another layout is refused.
inline constexpr std::uint32_t kLayoutVersion = 1;
inline constexpr std::uint64_t kMagic = 0x5354414747455253ull;  // "STAGGERS"
inline constexpr int kMaxLinks = 2;

/// How long a waiter spins before it sleeps on the futex (docs/performance.md measures the choice).
struct SpinPolicy {
  std::chrono::nanoseconds spin{std::chrono::microseconds(50)};  // busy polling, with the pause hint
};

/// One direction of a link. `seq` is the futex word.
struct alignas(64) Mailbox {
  std::atomic<std::uint32_t> seq;       // frames written so far
  std::atomic<std::uint32_t> sleepers;  // readers in FUTEX_WAIT on seq
  std::uint32_t size;                   // bytes of the frame
  std::uint32_t reserved;
  std::uint64_t offset;                 // of the frame's bytes from the segment's start
};

struct alignas(64) LinkHeader {
  Mailbox request, reply;
};

/// The start of a segment (all fields host byte order: a segment never leaves its host).
struct alignas(64) SegmentHeader {
  std::uint64_t magic;
  std::uint32_t version;
  std::uint32_t links;       // 1 or 2
  std::uint64_t token;       // the run's, from the Hello
  std::uint64_t capacity;    // bytes of each mailbox's frame
  std::uint64_t bytes;       // of the whole segment
  std::int64_t creator_pid;  // the coordinator
  std::int64_t server_pid;   // the module, once it mapped the segment
  alignas(64) std::atomic<std::uint32_t> doorbell;  // rung by every request on any link (futex word)
  std::atomic<std::uint32_t> doorbell_sleepers;
  alignas(64) LinkHeader link[kMaxLinks];
};

/// A mapped segment; unmapped (not unlinked) when destroyed.
class Segment {
 public:
  /// Creates "/<name>" with `links` links of `capacity` bytes each way, mode 0600; throws
  /// stagger::Error(io) naming the segment when it cannot.
  static Segment create(const std::string& name, int links, std::size_t capacity, std::uint64_t token);
  /// Maps an existing segment and checks that it is one of this run: owned by this user, mode 0600,
  /// this layout, this token. Throws stagger::Error(handshake) naming the segment and what differs.
  static Segment open(const std::string& name, std::uint64_t token);
  /// Removes the name (the mappings stay); no error if it is gone already.
  static void unlink(const std::string& name);
  /// Removes /dev/shm/stagger-<pid>-* of this user whose creating coordinator <pid> is gone.
  static void remove_stale();

  Segment() = default;
  Segment(Segment&& other) noexcept;
  Segment& operator=(Segment&& other) noexcept;
  Segment(const Segment&) = delete;
  Segment& operator=(const Segment&) = delete;
  ~Segment();

  const std::string& name() const { return name_; }
  SegmentHeader& header() const { return *static_cast<SegmentHeader*>(base_); }
  std::uint8_t* frame(const Mailbox& box) const { return static_cast<std::uint8_t*>(base_) + box.offset; }
  std::size_t capacity() const { return header().capacity; }
  int links() const { return static_cast<int>(header().links); }

 private:
  void* base_ = nullptr;
  std::size_t bytes_ = 0;
  std::string name_;
};

/// A name for a new segment of this process: "stagger-<pid>-<16 hex digits>-<role>".
std::string new_segment_name(const std::string& role);
/// A random token, never 0.
std::uint64_t random_token();

/// Writes `size` bytes already in the frame (write_frame: copies them first) and wakes its reader.
void publish(Mailbox& box, std::uint32_t size);
/// Rings the segment's doorbell: its server checks every link.
void ring(SegmentHeader& header);

/// Waits until `word` differs from `seen`: spins, then sleeps on the futex in slices of at most
/// 50 ms; `tick` runs after each slice (may throw; false stops the wait). False at the deadline
/// or when tick stopped it.
bool wait_change(std::atomic<std::uint32_t>& word, std::atomic<std::uint32_t>& sleepers, std::uint32_t seen,
                 std::chrono::steady_clock::time_point deadline, const SpinPolicy& policy,
                 const std::function<bool()>& tick);

}  // namespace stagger::wire::shm
