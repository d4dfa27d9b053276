// Reading a reference trajectory (CSV: t, then columns named as the scene's coordinates).
#include "scene_io/reference.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "stagger_core/error.hpp"

namespace stagger::scene_model {

Reference::Reference(const std::string& path, const std::vector<std::string>& names) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::bad_scene, path + ": cannot open the reference trajectory");
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) header.push_back(cell);
  }
  if (header.empty() || header[0] != "t") throw Error(ErrorCode::bad_scene, path + ":1: the first column must be t");
  for (std::size_t i = 0; i < names.size(); ++i) {
    for (std::size_t j = 1; j < header.size(); ++j) {
      if (header[j] == names[i]) columns_.emplace_back(static_cast<int>(i), static_cast<int>(j));
    }
  }
  if (columns_.empty()) throw Error(ErrorCode::bad_scene, path + ":1: no column matches a coordinate name of the scene");
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty()) continue;
    std::vector<double> row;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {
      char* end = nullptr;
      row.push_back(std::strtod(cell.c_str(), &end));
      if (end == cell.c_str()) throw Error(ErrorCode::bad_scene, path + ":" + std::to_string(line_no) + ": not a number: '" + cell + "'");
    }
    if (row.size() != header.size()) {
      throw Error(ErrorCode::bad_scene, path + ":" + std::to_string(line_no) + ": " + std::to_string(row.size()) +
                                            " columns, expected " + std::to_string(header.size()));
    }
    rows_[std::llround(row[0] * 1e6)] = std::move(row);
  }
}

double Reference::error(double t, const Eigen::VectorXd& q) const {
  const auto it = rows_.find(std::llround(t * 1e6));
  if (it == rows_.end() || std::abs(it->second[0] - t) > 1e-9 * std::max(1.0, std::abs(t))) return -1.0;
  double err = 0.0;
  for (const auto& [iq, ir] : columns_) err = std::max(err, std::abs(q[iq] - it->second[ir]));
  return err;
}

}  // namespace stagger::scene_model
