// libFuzzer target: arbitrary bytes as a CURVE key file (parse_key_text) and as an endpoint
// (is_private_endpoint). A bad key file must end in a named stagger::Error, never a crash.
#include <cstddef>
#include <cstdint>
#include <string>

#include "stagger/security.hpp"
#include "stagger_core/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const auto keys = stagger::wire::parse_key_text(text, "fuzz");
    for (const auto& key : keys.public_keys) {
      if (key.size() != 40) __builtin_trap();  // a key that parsed is a 40-character Z85 key
    }
  } catch (const stagger::Error&) {
  }
  (void)stagger::wire::is_private_endpoint(text);
  return 0;
}
