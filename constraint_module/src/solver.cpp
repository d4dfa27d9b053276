#include "constraint_module/solver.hpp"

#include <cmath>
#include <stdexcept>

#include "solvers.hpp"

namespace stagger::constraint {

const std::vector<std::string>& methods() {
  static const std::vector<std::string> kMethods{"staggered", "staggered-position"};
  return kMethods;
}

std::unique_ptr<Solver> make_solver(const scene_model::Model& model, const Settings& settings) {
  if (!(settings.eps >= 0.0) || !std::isfinite(settings.eps)) {
    throw std::invalid_argument("make_solver: eps must be a finite value >= 0, got " + std::to_string(settings.eps));
  }
  if (!(settings.h > 0.0)) throw std::invalid_argument("make_solver: h must be > 0, got " + std::to_string(settings.h));
  if (settings.method == "staggered") return make_staggered(model, settings, false);
  if (settings.method == "staggered-position") return make_staggered(model, settings, true);
  std::string known;
  for (const auto& name : methods()) known += (known.empty() ? "" : ", ") + name;
  throw std::invalid_argument("unknown constraint solver '" + settings.method + "' (known: " + known + ")");
}

}  // namespace stagger::constraint
