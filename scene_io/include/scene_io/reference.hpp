// A reference trajectory (tests/reference/ref_<scene>.csv): the error of a run against it.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace stagger::scene_model {

/// A reference trajectory (CSV with a header t, names...), looked up by time.
class Reference {
 public:
  /// Reads `path`; keeps the columns named in `names`. Throws stagger::Error(bad_scene).
  Reference(const std::string& path, const std::vector<std::string>& names);
  /// Max abs difference of the matched coordinates at time t, or a negative value if the
  /// reference has no row at t.
  double error(double t, const Eigen::VectorXd& q) const;
  std::size_t matched_columns() const { return columns_.size(); }

 private:
  std::vector<std::pair<int, int>> columns_;  // (index in q, index in a reference row)
  std::map<long long, std::vector<double>> rows_;  // key: t in microseconds
};

}  // namespace stagger::scene_model
