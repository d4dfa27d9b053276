// core::SolverConfig <-> wire::SolverConfig (the Hello's solver configuration).
#pragma once

#include <string>
#include <utility>

#include "stagger_core/solver_config.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::wire {

/// The built-in methods and their enum values; any other name travels as SolverConfig::OTHER.
inline SolverConfig::Method method_of(const std::string& name) {
  static const std::pair<const char*, SolverConfig::Method> known[] = {
      {"staggered", SolverConfig::STAGGERED},           {"staggered-position", SolverConfig::STAGGERED_POSITION},
      {"staggered-projected", SolverConfig::STAGGERED_PROJECTED}, {"baumgarte", SolverConfig::BAUMGARTE},
      {"baumgarte2", SolverConfig::BAUMGARTE2},         {"penalty", SolverConfig::PENALTY},
      {"augmented-lagrangian", SolverConfig::AUGMENTED_LAGRANGIAN}};
  for (const auto& [known_name, method] : known) {
    if (name == known_name) return method;
  }
  return SolverConfig::OTHER;
}

inline void put(const core::SolverConfig& c, SolverConfig* out) {
  out->set_method(method_of(c.method));
  out->set_method_name(c.method);
  out->set_eps(c.eps);
  out->set_gamma(c.gamma);
  out->set_alpha(c.alpha);
  out->set_beta(c.beta);
  out->set_tol(c.tol);
  out->set_max_passes(c.max_passes);
  out->set_predictor(c.predictor);
  out->set_restart_at_events(c.restart_at_events);
}

inline core::SolverConfig get(const SolverConfig& in) {
  core::SolverConfig c;
  c.method = in.method_name();
  c.eps = in.eps();
  c.gamma = in.gamma();
  c.alpha = in.alpha();
  c.beta = in.beta();
  c.tol = in.tol();
  c.max_passes = in.max_passes();
  c.predictor = in.predictor();
  c.restart_at_events = in.restart_at_events();
  return c;
}

}  // namespace stagger::wire
