// Command-line checks shared by the executables (coordinator, sweep, the modules): an integer option
// in a stated range, refused with a message that names the unit and both ends (CLI11's PositiveNumber
// prints the range of a double, 300 digits, and a value past the integer's range only "Could not convert").
#pragma once

#include <charconv>
#include <cstdint>
#include <string>
#include <system_error>

#include <CLI/CLI.hpp>

namespace stagger::wire {

/// A CLI11 check: the value is a whole number from lo to hi (decimal digits, an optional '-').
/// Anything else, including a value past std::int64_t, is refused before conversion; CLI11 prints
/// "--flag: must be a whole number of <unit> from lo to hi, got <text>".
inline CLI::Validator whole_number(std::int64_t lo, std::int64_t hi, const std::string& unit) {
  const std::string rule = "must be a whole number" + (unit.empty() ? std::string() : " of " + unit) + " from " +
                           std::to_string(lo) + " to " + std::to_string(hi);
  return CLI::Validator(
      [rule, lo, hi](std::string& text) -> std::string {
        std::int64_t value = 0;
        const char* end = text.data() + text.size();
        const auto [stop, ec] = std::from_chars(text.data(), end, value);
        if (ec == std::errc() && stop == end && value >= lo && value <= hi) return {};
        return rule + ", got " + (text.empty() ? std::string("nothing") : text);
      },
      "INT in [" + std::to_string(lo) + " - " + std::to_string(hi) + "]");
}

/// The longest receive or idle timeout on the command line: one day, in milliseconds (an int, and
/// the Hello's uint32 peer_timeout_ms).
inline constexpr std::int64_t kMaxTimeoutMs = 86'400'000;

}  // namespace stagger::wire
