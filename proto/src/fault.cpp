#include "stagger/fault.hpp"

#include <signal.h>
#include <unistd.h>

#include <cstdlib>
#include <optional>

#include "stagger_core/error.hpp"

namespace stagger::fault {

namespace {

struct Fault {
  std::string role, action;
  std::int64_t step = -1;
};

const std::optional<Fault>& configured() {
  static const std::optional<Fault> fault = []() -> std::optional<Fault> {
    const char* spec = std::getenv("STAGGER_FAULT_INJECT");
    if (!spec) return std::nullopt;
    const std::string s(spec);
    const auto a = s.find(':'), b = s.rfind(':');
    if (a == std::string::npos || b == a) return std::nullopt;
    return Fault{s.substr(0, a), s.substr(a + 1, b - a - 1), std::strtoll(s.c_str() + b + 1, nullptr, 10)};
  }();
  return fault;
}

void act(const std::string& action) {
  if (action == "kill") ::kill(::getpid(), SIGKILL);
  if (action == "stop") ::kill(::getpid(), SIGSTOP);
  if (action == "exit") ::_exit(42);
}

}  // namespace

bool armed(const std::string& role) { return configured() && configured()->role == role; }

void at_step(const std::string& role, std::int64_t step) {
  const auto& f = configured();
  if (f && f->role == role && f->step == step) act(f->action);
}

bool garbage_at(const std::string& role, std::int64_t step) {
  const auto& f = configured();
  return f && f->role == role && f->step == step && f->action == "garbage";
}

wire::Handler wrap(const std::string& role, wire::Handler handler) {
  if (!configured() || configured()->role != role) return handler;
  return [role, handler = std::move(handler)](const wire::Request& r) {
    // A step begins with its Predict, its Pass, its Step, or the Apply that adopts its speculated predictor.
    const std::int64_t step = r.has_predict()                        ? r.predict().step()
                              : r.has_pass()                         ? r.pass().step()
                              : r.has_step()                         ? r.step().step()
                              : r.has_apply() && r.apply().adopt() > 0 ? r.apply().adopt()
                                                                     : -1;
    if (step >= 0) {
      at_step(role, step);
      if (garbage_at(role, step)) throw Error(ErrorCode::bad_message, "__garbage__");
    }
    return handler(r);
  };
}

}  // namespace stagger::fault
