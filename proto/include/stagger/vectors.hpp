// Eigen <-> repeated double, the only conversions between numerics and the wire.
#pragma once

#include <cstring>
#include <string_view>

#include <Eigen/Core>
#include <google/protobuf/repeated_field.h>

#include "stagger_core/error.hpp"

namespace stagger::wire {

using Doubles = google::protobuf::RepeatedField<double>;

inline void put(const Eigen::VectorXd& x, Doubles* out) {
  out->Resize(static_cast<int>(x.size()), 0.0);
  if (x.size()) std::memcpy(out->mutable_data(), x.data(), sizeof(double) * static_cast<std::size_t>(x.size()));
}

/// Copies a wire vector into an Eigen vector of the expected size, else bad_message naming the
/// message and field ("Apply.f has 3 entries, expected 4").
/// Into `out`, whose storage is reused when it has the size already (no allocation per message).
inline void get_into(const Doubles& in, Eigen::Index expected, std::string_view field, Eigen::VectorXd& out) {
  if (in.size() != expected) {
    throw Error(ErrorCode::bad_message, std::string(field) + " has " + std::to_string(in.size()) +
                                            " entries, expected " + std::to_string(expected));
  }
  out.resize(expected);
  if (expected) std::memcpy(out.data(), in.data(), sizeof(double) * static_cast<std::size_t>(expected));
}

inline Eigen::VectorXd get(const Doubles& in, Eigen::Index expected, std::string_view field) {
  Eigen::VectorXd x;
  get_into(in, expected, field, x);
  return x;
}

/// As get(), but an empty field means "zero vector".
inline Eigen::VectorXd get_or_zero(const Doubles& in, Eigen::Index expected, std::string_view field) {
  if (in.empty()) return Eigen::VectorXd::Zero(expected);
  return get(in, expected, field);
}

}  // namespace stagger::wire
