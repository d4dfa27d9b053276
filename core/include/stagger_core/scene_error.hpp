// Semantic errors in a scene description: which field (by the scene file's field names), and what
// is wrong with it.
#pragma once

#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace stagger::scene_model {

/// A path to a field of the scene, e.g. constraints[2].revolute.a.body.
struct FieldPath {
  std::vector<std::pair<std::string, int>> parts;  // field name, index (-1: not repeated)
  FieldPath child(std::string name, int index = -1) const;
  std::string str() const;
};

/// A semantic error in a scene: which field, and what is wrong with it.
class SceneError : public std::invalid_argument {
 public:
  SceneError(FieldPath path, const std::string& what);
  const FieldPath& path() const { return path_; }
  const std::string& detail() const { return detail_; }

 private:
  FieldPath path_;
  std::string detail_;
};

}  // namespace stagger::scene_model
