#include "stagger/shm.hpp"

#include <fcntl.h>
#include <linux/futex.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <random>

#include "stagger_core/error.hpp"

namespace stagger::wire::shm {

namespace {

constexpr std::uint64_t round_up(std::uint64_t x) { return (x + 63) & ~std::uint64_t{63}; }

std::string errno_text() { return std::strerror(errno); }

void futex_wait(std::atomic<std::uint32_t>& word, std::uint32_t expected, std::chrono::nanoseconds slice) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(slice.count() / 1000000000);
  ts.tv_nsec = static_cast<long>(slice.count() % 1000000000);
  // Shared (not FUTEX_PRIVATE_FLAG): the word is in memory mapped by two processes. Returns at once
  // if the word is no longer `expected` (no lost wake-up), on a wake, a signal or the slice's end.
  (void)::syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&word), FUTEX_WAIT, expected, &ts, nullptr, 0);
}

void futex_wake(std::atomic<std::uint32_t>& word) {
  (void)::syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(&word), FUTEX_WAKE, 1 << 30, nullptr, nullptr, 0);
}

inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__)
  asm volatile("yield");
#endif
}

}  // namespace

std::uint64_t random_token() {
  std::random_device device;
  std::uint64_t token = 0;
  while (token == 0) token = (static_cast<std::uint64_t>(device()) << 32) ^ device();
  return token;
}

bool process_alive(std::int64_t pid) {
  if (pid <= 0) return true;  // not known: nothing to watch
  if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) return false;
  char path[64];
  std::snprintf(path, sizeof path, "/proc/%lld/stat", static_cast<long long>(pid));
  std::FILE* f = std::fopen(path, "r");
  if (!f) return true;  // no /proc: kill() said it exists
  char line[512] = {};
  const std::size_t got = std::fread(line, 1, sizeof line - 1, f);
  std::fclose(f);
  const char* close = std::strrchr(line, ')');
  return !(got > 0 && close && close[1] == ' ' && close[2] == 'Z');
}

std::string new_segment_name(const std::string& role) {
  char text[80];
  std::snprintf(text, sizeof text, "stagger-%lld-%016llx-%s", static_cast<long long>(::getpid()),
                static_cast<unsigned long long>(random_token()), role.c_str());
  return text;
}

Segment Segment::create(const std::string& name, int links, std::size_t capacity, std::uint64_t token, int ring) {
  if (links < 1 || links > kMaxLinks || ring < 1) throw Error(ErrorCode::io, "shared memory " + name + ": bad layout");
  const std::uint64_t frame = round_up(capacity);
  const std::uint64_t stride = 64 + frame;
  const std::uint64_t bytes = round_up(sizeof(SegmentHeader)) + (2 * static_cast<std::uint64_t>(links) + ring - 1) * stride;
  const int fd = ::shm_open(("/" + name).c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw Error(ErrorCode::io, "cannot create shared memory /dev/shm/" + name + ": " + errno_text());
  ::fchmod(fd, 0600);  // whatever the umask
  if (::ftruncate(fd, static_cast<off_t>(bytes)) != 0) {
    const std::string why = errno_text();
    ::close(fd);
    ::shm_unlink(("/" + name).c_str());
    throw Error(ErrorCode::io, "cannot size shared memory /dev/shm/" + name + " to " + std::to_string(bytes) + " bytes: " + why);
  }
  void* base = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  ::close(fd);
  if (base == MAP_FAILED) {
    const std::string why = errno_text();
    ::shm_unlink(("/" + name).c_str());
    throw Error(ErrorCode::io, "cannot map shared memory /dev/shm/" + name + ": " + why);
  }
  Segment s;
  s.base_ = base;
  s.bytes_ = bytes;
  s.name_ = name;
  auto* h = new (base) SegmentHeader{};  // the file is zero-filled: every word starts at 0
  h->version = kLayoutVersion;
  h->links = static_cast<std::uint32_t>(links);
  h->token = token;
  h->capacity = frame;
  h->bytes = bytes;
  h->creator_pid = ::getpid();
  std::uint64_t offset = round_up(sizeof(SegmentHeader));
  for (int i = 0; i < links; ++i) {
    for (Mailbox* box : {&h->link[i].request, &h->link[i].reply}) {
      box->slots = box == &h->link[0].reply ? static_cast<std::uint32_t>(ring) : 1;
      box->offset = offset;
      box->stride = stride;
      offset += box->slots * stride;
    }
  }
  std::atomic_thread_fence(std::memory_order_release);
  h->magic = kMagic;  // last: a header without it is not yet (or not) a segment
  return s;
}

Segment Segment::open(const std::string& name, std::uint64_t token) {
  const std::string where = "shared memory /dev/shm/" + name;
  if (name.empty() || name.find('/') != std::string::npos) throw Error(ErrorCode::handshake, where + ": not a segment name");
  const int fd = ::shm_open(("/" + name).c_str(), O_RDWR | O_CLOEXEC | O_NOFOLLOW, 0);
  if (fd < 0) throw Error(ErrorCode::handshake, "cannot open " + where + ": " + errno_text());
  struct stat st {};
  if (::fstat(fd, &st) != 0 || st.st_uid != ::geteuid() || (st.st_mode & 0777) != 0600 ||
      static_cast<std::size_t>(st.st_size) < sizeof(SegmentHeader)) {
    ::close(fd);
    char why[160];
    std::snprintf(why, sizeof why, ": refused: owned by uid %u with mode %03o (%lld bytes); a segment of this run is "
                  "this user's (uid %u), mode 600", static_cast<unsigned>(st.st_uid), static_cast<unsigned>(st.st_mode & 0777),
                  static_cast<long long>(st.st_size), static_cast<unsigned>(::geteuid()));
    throw Error(ErrorCode::handshake, where + why);
  }
  const std::size_t bytes = static_cast<std::size_t>(st.st_size);
  void* base = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  ::close(fd);
  if (base == MAP_FAILED) throw Error(ErrorCode::handshake, "cannot map " + where + ": " + errno_text());
  Segment s;
  s.base_ = base;
  s.bytes_ = bytes;
  s.name_ = name;
  const SegmentHeader& h = s.header();
  std::atomic_thread_fence(std::memory_order_acquire);
  if (h.magic != kMagic || h.version != kLayoutVersion) {
    throw Error(ErrorCode::handshake, where + ": refused: not a Stagger segment of layout " + std::to_string(kLayoutVersion));
  }
  if (h.token != token) throw Error(ErrorCode::handshake, where + ": refused: it belongs to another run (its token differs)");
  const bool fits = h.bytes == bytes && h.links >= 1 && h.links <= kMaxLinks &&
                    [&] {
                      for (std::uint32_t i = 0; i < h.links; ++i) {
                        for (const Mailbox* box : {&h.link[i].request, &h.link[i].reply}) {
                          if (box->slots < 1 || box->stride != 64 + h.capacity || box->offset < sizeof(SegmentHeader) ||
                              box->offset + box->slots * box->stride > bytes) {
                            return false;
                          }
                        }
                      }
                      return true;
                    }();
  if (!fits) throw Error(ErrorCode::handshake, where + ": refused: its header does not fit its size");
  return s;
}

void Segment::unlink(const std::string& name) {
  if (!name.empty()) (void)::shm_unlink(("/" + name).c_str());
}

void Segment::remove_stale() {
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/dev/shm", ec)) {
    const std::string name = entry.path().filename().string();
    long long pid = 0;
    if (std::sscanf(name.c_str(), "stagger-%lld-", &pid) != 1 || pid <= 0) continue;
    struct stat st {};
    if (::stat(entry.path().c_str(), &st) != 0 || st.st_uid != ::geteuid()) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;  // its coordinator lives
    unlink(name);
  }
}

Segment::Segment(Segment&& other) noexcept { *this = std::move(other); }

Segment& Segment::operator=(Segment&& other) noexcept {
  if (this != &other) {
    if (base_) ::munmap(base_, bytes_);
    base_ = other.base_;
    bytes_ = other.bytes_;
    name_ = std::move(other.name_);
    other.base_ = nullptr;
    other.bytes_ = 0;
  }
  return *this;
}

Segment::~Segment() {
  if (base_) ::munmap(base_, bytes_);
}

void publish(const Segment& segment, Mailbox& box, std::uint32_t size, bool lazy) {
  segment.frame_size(box, box.seq.load(std::memory_order_relaxed)) = size;
  const std::uint32_t written = box.seq.fetch_add(1, std::memory_order_seq_cst) + 1;  // release (and the Dekker pair below)
  if (lazy && written - box.read.load(std::memory_order_relaxed) < (box.slots + 1) / 2) return;
  if (box.sleepers.load(std::memory_order_seq_cst) > 0) futex_wake(box.seq);
}

void consume(Mailbox& box) {
  box.read.fetch_add(1, std::memory_order_seq_cst);
  if (box.writers.load(std::memory_order_seq_cst) > 0) futex_wake(box.read);
}

bool wait_room(Mailbox& box, std::chrono::steady_clock::time_point deadline, const SpinPolicy& policy,
               const std::function<bool()>& tick) {
  for (;;) {
    const std::uint32_t read = box.read.load(std::memory_order_acquire);
    if (box.seq.load(std::memory_order_relaxed) - read < box.slots) return true;
    if (!wait_change(box.read, box.writers, read, deadline, policy, tick)) return false;
  }
}

void ring(SegmentHeader& header) {
  header.doorbell.fetch_add(1, std::memory_order_seq_cst);
  if (header.doorbell_sleepers.load(std::memory_order_seq_cst) > 0) futex_wake(header.doorbell);
}

bool wait_change(std::atomic<std::uint32_t>& word, std::atomic<std::uint32_t>& sleepers, std::uint32_t seen,
                 std::chrono::steady_clock::time_point deadline, const SpinPolicy& policy,
                 const std::function<bool()>& tick) {
  using Clock = std::chrono::steady_clock;
  if (word.load(std::memory_order_acquire) != seen) return true;
  using std::chrono::nanoseconds;
  const nanoseconds budget = policy.budget.count() < 0 ? policy.spin : policy.budget;
  const auto spin_end = Clock::now() + budget;
  // No sched_yield: on a loaded machine it hands the core to whatever else runs there for a whole time
  // slice; the futex wake-up below brings a sleeper back at once (measured: docs/performance.md).
  while (budget.count() > 0) {
    for (int j = 0; j < 64; ++j) {
      if (word.load(std::memory_order_acquire) != seen) {
        policy.budget = std::min(policy.spin, std::max(2 * budget, nanoseconds(1000)));
        return true;
      }
      cpu_relax();
    }
    if (Clock::now() >= spin_end) break;
  }
  // After the sleep: a wait that ended within the longest spin (its wake-up included) would have been
  // caught by spinning, so the next one spins in full; only a longer one (the peer was not running)
  // halves it. Halving after every sleep could spiral down: once the budget is below one round trip
  // (about 1.3 us here), every wait sleeps and wakes in 10-15 us, none ends while spinning, and nothing
  // brings the spin back.
  const auto adapt = [&] {
    policy.budget = (Clock::now() - spin_end) + budget <= policy.spin  // the whole wait
                        ? policy.spin
                        : std::min(policy.spin, std::max(budget / 2, nanoseconds(1000)));
  };
  for (;;) {
    const auto now = Clock::now();
    if (now >= deadline) {
      adapt();
      return word.load(std::memory_order_acquire) != seen;
    }
    const auto slice = std::min<Clock::duration>(deadline - now, std::chrono::milliseconds(50));
    sleepers.fetch_add(1, std::memory_order_seq_cst);
    if (word.load(std::memory_order_seq_cst) == seen) futex_wait(word, seen, slice);
    sleepers.fetch_sub(1, std::memory_order_seq_cst);
    if (word.load(std::memory_order_acquire) != seen) {
      adapt();
      return true;
    }
    if (tick && !tick()) {
      adapt();
      return false;
    }
  }
}

}  // namespace stagger::wire::shm
