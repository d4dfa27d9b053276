// Error tiers (STYLE.md): caller errors throw std::invalid_argument; runtime failures throw
// stagger::Error with a code, the step index and t; our own bugs assert.
#pragma once

#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>

namespace stagger {

enum class ErrorCode {
  bad_scene,        // the scene file or a setting is invalid
  bad_message,      // a malformed or unexpected message
  handshake,        // protocol version, scene digest, role or size mismatch
  timeout,          // a peer did not answer in time
  peer_failed,      // a peer died or replied with an error
  solver_failed,    // a factorization failed or a value became non-finite
  io,               // a file could not be written
  not_implemented,  // a feature that is not built yet
  interrupted,      // stopped by a signal (SIGINT, SIGTERM, SIGHUP)
};

std::string_view to_string(ErrorCode code);

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& what, std::int64_t step = -1, double t = 0.0);
  ErrorCode code() const { return code_; }
  std::int64_t step() const { return step_; }
  double t() const { return t_; }
  /// Where the failure arose when not in the process that reports it: "dynamics" for the dynamics
  /// module behind the constraint module's pass link; "" otherwise (ErrorReply.origin).
  const std::string& origin() const { return origin_; }
  Error& from(std::string origin) {
    origin_ = std::move(origin);
    return *this;
  }

 private:
  std::string origin_;
  ErrorCode code_;
  std::int64_t step_;
  double t_;
};

/// Throws std::invalid_argument "where: what has got entries, expected expected".
inline void require_size(std::string_view where, std::string_view what, long got, long expected) {
  if (got == expected) return;
  std::ostringstream msg;
  msg << where << ": " << what << " has " << got << " entries, expected " << expected;
  throw std::invalid_argument(msg.str());
}

}  // namespace stagger
