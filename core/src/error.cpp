#include "stagger_core/error.hpp"

#include <sstream>

namespace stagger {

std::string_view to_string(ErrorCode code) {
  switch (code) {
    case ErrorCode::bad_scene: return "bad_scene";
    case ErrorCode::bad_message: return "bad_message";
    case ErrorCode::handshake: return "handshake";
    case ErrorCode::timeout: return "timeout";
    case ErrorCode::peer_failed: return "peer_failed";
    case ErrorCode::solver_failed: return "solver_failed";
    case ErrorCode::io: return "io";
    case ErrorCode::not_implemented: return "not_implemented";
    case ErrorCode::interrupted: return "interrupted";
  }
  return "unknown";
}

namespace {
std::string with_context(const std::string& what, std::int64_t step, double t) {
  if (step < 0) return what;
  std::ostringstream msg;
  msg << what << " (step " << step << ", t = " << t << " s)";
  return msg.str();
}
}  // namespace

Error::Error(ErrorCode code, const std::string& what, std::int64_t step, double t)
    : std::runtime_error(with_context(what, step, t)), code_(code), step_(step), t_(t) {}

}  // namespace stagger
