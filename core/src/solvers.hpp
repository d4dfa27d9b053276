// Internal: factories of the built-in constraint solvers.
#pragma once

#include <string>

#include "stagger_core/solver.hpp"

namespace stagger::constraint {

/// variant: "literal", "position" or "projected".
std::unique_ptr<Solver> make_staggered(const scene_model::Model& model, const Settings& settings,
                                       const std::string& variant);
std::unique_ptr<Solver> make_baumgarte(const scene_model::Model& model, const Settings& settings, bool second_order);
std::unique_ptr<Solver> make_penalty(const scene_model::Model& model, const Settings& settings, bool augmented);

}  // namespace stagger::constraint
