// The shared-memory data plane (--transport shm; docs/protocol.md "Shared memory", decision 33).
//
// A segment belongs to one module of one run: the coordinator creates it (shm_open O_CREAT|O_EXCL,
// mode 0600, a random name and a random 64-bit token), tells the module its name and token in the
// Hello, and the name is unlinked as soon as every process of the run has mapped it, so no crash
// leaves it behind. It holds the module's doorbell and one link per client of that module (the
// coordinator; for the dynamics module also the constraint module's pass link). A link is two
// boxes, the requests and the replies, each a ring of frames of at most `capacity` bytes.
//
// A frame is one serialized stagger.wire.Request or Reply, exactly the bytes ZeroMQ would carry.
// Writing: wait for room, the payload, its size, then seq += 1 and a futex wake if a reader sleeps.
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
/// Adaptive: a wait that lasted longer than `spin` in all (the peer was not running) halves the next
/// one's spin (to 1 us); a wait that ended while spinning doubles it, and one that slept but ended
/// within `spin` (spinning would have caught it) restores it in full (to `spin`). So a loaded machine,
/// where the peer is often not running, sleeps at once and a quiet one spins through a pass.
struct SpinPolicy {
  std::chrono::nanoseconds spin{std::chrono::microseconds(50)};  // the most a wait spins (pause hint)
  mutable std::chrono::nanoseconds budget{-1};                     // this waiter's spin now (-1: spin)
};

/// The coordinator's: it never spins (on two cores the two modules need them; the steps it waits for
/// come in batches, and a sleeping coordinator is woken once per half ring).
inline constexpr SpinPolicy kNoSpin{std::chrono::nanoseconds(0)};

/// One direction of a link: a ring of `slots` frames (1: a mailbox). The writer waits for room
/// (seq - read < slots), writes slot seq % slots, then seq += 1; the reader takes slot read % slots
/// while read != seq, then read += 1. `seq` is the reader's futex word, `read` a waiting writer's.
struct alignas(64) Mailbox {
  std::atomic<std::uint32_t> seq;       // frames written so far
  std::atomic<std::uint32_t> sleepers;  // readers in FUTEX_WAIT on seq
  std::atomic<std::uint32_t> read;      // frames the reader took
  std::atomic<std::uint32_t> writers;   // writers in FUTEX_WAIT on read (the ring was full)
  std::uint32_t slots;                  // frames it holds
  std::uint32_t reserved;
  std::uint64_t offset;                 // of slot 0 from the segment's start
  std::uint64_t stride;                 // from one slot to the next: 64 bytes (the frame's size) + capacity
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
  /// Creates "/<name>" with `links` links of `capacity` bytes each way, mode 0600; the replies of
  /// link 0 are a ring of `ring` frames (the other boxes hold one). Throws stagger::Error(io) naming
  /// the segment when it cannot.
  static Segment create(const std::string& name, int links, std::size_t capacity, std::uint64_t token, int ring = 1);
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
  /// The bytes of frame number `index` of `box` (its slot index % slots), and its size word.
  std::uint8_t* frame(const Mailbox& box, std::uint32_t index) const {
    return static_cast<std::uint8_t*>(base_) + box.offset + (index % box.slots) * box.stride + 64;
  }
  std::uint32_t& frame_size(const Mailbox& box, std::uint32_t index) const {
    return *reinterpret_cast<std::uint32_t*>(frame(box, index) - 64);
  }
  std::size_t capacity() const { return header().capacity; }
  int links() const { return static_cast<int>(header().links); }

 private:
  void* base_ = nullptr;
  std::size_t bytes_ = 0;
  std::string name_;
};

/// Whether process `pid` exists and is not a zombie (a peer that died but was not yet reaped is gone).
bool process_alive(std::int64_t pid);

/// A name for a new segment of this process: "stagger-<pid>-<16 hex digits>-<role>".
std::string new_segment_name(const std::string& role);
/// A random token, never 0.
std::uint64_t random_token();

/// Frame number box.seq (written in place: segment.frame(box, box.seq)) of `size` bytes is complete:
/// seq += 1, and its reader is woken if it sleeps. The writer waited for room first (wait_room).
/// `lazy` (a frame that more follow): the sleeping reader is woken only once half the ring is full.
void publish(const Segment& segment, Mailbox& box, std::uint32_t size, bool lazy = false);
/// The reader took frame number box.read: read += 1, and a writer waiting for room is woken.
void consume(Mailbox& box);
/// Rings the segment's doorbell: its server checks every link.
void ring(SegmentHeader& header);

/// Waits until `word` differs from `seen`: spins, then sleeps on the futex in slices of at most
/// 50 ms; `tick` runs after each slice (may throw; false stops the wait). False at the deadline
/// or when tick stopped it.
bool wait_change(std::atomic<std::uint32_t>& word, std::atomic<std::uint32_t>& sleepers, std::uint32_t seen,
                 std::chrono::steady_clock::time_point deadline, const SpinPolicy& policy,
                 const std::function<bool()>& tick);

/// Waits until `box` has room for one more frame (as wait_change, on box.read).
bool wait_room(Mailbox& box, std::chrono::steady_clock::time_point deadline, const SpinPolicy& policy,
               const std::function<bool()>& tick);

}  // namespace stagger::wire::shm
