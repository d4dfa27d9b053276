#include "stagger_core/solver.hpp"

#include <cmath>
#include <stdexcept>

#include "solvers.hpp"

namespace stagger::constraint {

Eigen::VectorXd remap_rows(const Eigen::VectorXd& old, const std::vector<int>& old_of_new) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(old_of_new.size()));
  for (std::size_t i = 0; i < old_of_new.size(); ++i) {
    if (old_of_new[i] >= 0) out[static_cast<Eigen::Index>(i)] = old[old_of_new[i]];
  }
  return out;
}

void pack(std::vector<double>& out, const Eigen::VectorXd& x) {
  out.push_back(static_cast<double>(x.size()));
  out.insert(out.end(), x.data(), x.data() + x.size());
}

Eigen::VectorXd unpack(const std::vector<double>& in, std::size_t& at) {
  if (at >= in.size()) throw std::invalid_argument("restore: the saved state is too short");
  const auto size = static_cast<std::size_t>(in[at++]);
  if (at + size > in.size()) throw std::invalid_argument("restore: the saved state is too short");
  Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXd>(in.data() + at, static_cast<Eigen::Index>(size));
  at += size;
  return x;
}

const std::vector<std::string>& methods() {
  static const std::vector<std::string> kMethods{"staggered",  "staggered-position", "staggered-projected",
                                                 "baumgarte",  "baumgarte2",         "penalty",
                                                 "augmented-lagrangian"};
  return kMethods;
}

std::unique_ptr<Solver> make_solver(const scene_model::Model& model, const Settings& settings) {
  if (!(settings.eps >= 0.0) || !std::isfinite(settings.eps)) {
    throw std::invalid_argument("make_solver: eps must be a finite value >= 0, got " + std::to_string(settings.eps));
  }
  if (!(settings.h > 0.0)) throw std::invalid_argument("make_solver: h must be > 0, got " + std::to_string(settings.h));
  const std::string& name = settings.method;
  if (name == "staggered") return make_staggered(model, settings, "literal");
  if (name == "staggered-position") return make_staggered(model, settings, "position");
  if (name == "staggered-projected") return make_staggered(model, settings, "projected");
  if (name == "baumgarte" || name == "baumgarte2") {
    for (double gain : {settings.gamma, settings.alpha, settings.beta}) {
      if (!(gain >= 0.0) || !std::isfinite(gain)) {
        throw std::invalid_argument("make_solver: Baumgarte gains gamma, alpha, beta must be >= 0");
      }
    }
    return make_baumgarte(model, settings, name == "baumgarte2");
  }
  if (name == "penalty" || name == "augmented-lagrangian") {
    if (!(settings.eps > 0.0)) {
      throw std::invalid_argument("make_solver: " + name + " needs eps > 0 (lambda = Phi/eps), got " +
                                  std::to_string(settings.eps));
    }
    return make_penalty(model, settings, name == "augmented-lagrangian");
  }
  std::string known;
  for (const auto& m : methods()) known += (known.empty() ? "" : ", ") + m;
  throw std::invalid_argument("unknown constraint solver '" + name + "' (known: " + known + ")");
}

}  // namespace stagger::constraint
