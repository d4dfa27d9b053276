// Internal: factories of the built-in constraint solvers.
#pragma once

#include "constraint_module/solver.hpp"

namespace stagger::constraint {

std::unique_ptr<Solver> make_staggered(const scene_model::Model& model, const Settings& settings, bool position);

}  // namespace stagger::constraint
