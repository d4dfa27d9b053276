// libFuzzer target: arbitrary bytes as a sequence of requests to a module's handler (the same code
// that serves the socket), built from the crank scene. The input is cut into messages by a 2-byte
// length prefix, so that the fuzzer reaches states past the handshake. Every request gets a reply
// (an ErrorReply for bad ones); nothing may crash. FUZZ_ROLE selects the module at compile time.
#include <cstddef>
#include <cstdint>
#include <string>

#include "stagger/channel.hpp"

#if FUZZ_ROLE_DYNAMICS
#include "dynamics_module/server.hpp"
namespace module = stagger::dynamics;
#else
#include "constraint_module/server.hpp"
namespace module = stagger::constraint;
#endif

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string scene = std::string(STAGGER_SOURCE_DIR) + "/scenes/slider_crank.pbtxt";
  const stagger::wire::Handler handler = module::make_handler(scene);  // a fresh session per input
  std::size_t at = 0;
  while (at + 2 <= size) {
    const std::size_t length = std::min<std::size_t>(size - at - 2, data[at] | (data[at + 1] << 8));
    bool shutdown = false;
    const std::string reply = stagger::wire::handle_bytes(handler, data + at + 2, length, &shutdown);
    stagger::wire::Reply parsed;
    if (!parsed.ParseFromString(reply)) __builtin_trap();  // a reply must always be a message
    at += 2 + length;
    if (shutdown) break;
  }
  return 0;
}
