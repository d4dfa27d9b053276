#include "stagger_core/scene_error.hpp"

namespace stagger::scene_model {

FieldPath FieldPath::child(std::string name, int index) const {
  FieldPath p = *this;
  p.parts.emplace_back(std::move(name), index);
  return p;
}

std::string FieldPath::str() const {
  std::string s;
  for (const auto& [name, index] : parts) {
    if (!s.empty()) s += '.';
    s += name;
    if (index >= 0) s += "[" + std::to_string(index) + "]";
  }
  return s;
}

SceneError::SceneError(FieldPath path, const std::string& what)
    : std::invalid_argument(path.str() + ": " + what), path_(std::move(path)), detail_(what) {}

}  // namespace stagger::scene_model
