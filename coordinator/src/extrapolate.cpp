// Richardson extrapolation of whole runs (--extrapolate): the trapezoidal rule is symmetric, so its
// global error expands in even powers of h; the runs at h and h/2 combine at their common output
// times to (4 y_{h/2} - y_h) / 3, of order 4 where the solution is smooth (docs/decisions.md 20).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "coordinator/reference.hpp"
#include "coordinator/run.hpp"
#include "output.hpp"
#include "scene_model/model.hpp"
#include "stagger/error.hpp"

namespace stagger::coordinator {

namespace {

struct Row {
  std::vector<double> cells;  // every column but `events`
  int passes = 0;
};

// trajectory.csv of a sub-run, keyed by t in nanoseconds (both runs' times are t0 + k h exactly).
std::map<long long, Row> read_rows(const std::string& path, int events_column) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::io, path + ": cannot read");
  std::map<long long, Row> rows;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    Row row;
    std::stringstream cells(line);
    std::string cell;
    for (int column = 0; std::getline(cells, cell, ','); ++column) {
      if (column != events_column) row.cells.push_back(std::strtod(cell.c_str(), nullptr));
    }
    rows[std::llround(row.cells.front() * 1e9)] = std::move(row);
  }
  return rows;
}

std::string first_failure(const Summary& coarse, const Summary& fine) {
  if (coarse.status != "ok") return "the run at h: " + coarse.status;
  if (fine.status != "ok") return "the run at h/2: " + fine.status;
  return "ok";
}

}  // namespace

Summary run_extrapolated(const RunOptions& options) {
  const scene_model::LoadedScene& loaded = options.scene;
  const Settings settings = resolve_settings(loaded, options.overrides);
  auto refuse = [](const std::string& why) { throw Error(ErrorCode::bad_scene, "--extrapolate: " + why); };
  if (loaded.scene.events_size() > 0) {
    refuse("the scene has events; the two runs would switch at different times and the error has no smooth expansion");
  }
  if (!options.dynamics_endpoint.empty() || !options.constraint_endpoint.empty()) {
    refuse("needs two pairs of modules it starts itself, not --dynamics-endpoint / --constraint-endpoint");
  }
  if (options.record || options.checkpoint_every > 0 || options.resume) {
    refuse("not with --record, --checkpoint-every or --resume");
  }
  const double h = settings.h, interval = settings.h * static_cast<double>(settings.output_stride);
  const std::string name = loaded.scene.name().empty() ? "scene" : loaded.scene.name();
  const std::string out_dir =
      options.out_dir.empty() ? "results/" + name + "-" + settings.method + "-extrapolated" : options.out_dir;
  std::filesystem::create_directories(out_dir);

  // The two runs: the same settings, h and h/2, rows at the same times.
  RunOptions sub = options;
  sub.extrapolate = false;
  sub.plot = false;
  sub.progress = options.progress;
  sub.overrides.output_interval = interval;
  sub.overrides.h = h;
  sub.out_dir = out_dir + "/h";
  const Summary coarse = run(sub);
  sub.overrides.h = h / 2;
  sub.out_dir = out_dir + "/h2";
  const Summary fine = run(sub);

  // Combine row by row, as far as both got.
  const scene_model::Model model(loaded.scene);
  const int n = model.n(), m_all = static_cast<int>(model.all_row_names().size());
  const bool energy = model.conservative();
  const int events_column = 1 + 2 * n + 2 * m_all + 4;  // t, q, v, lambda, phi, max_abs_phi, passes, active_rows, cond_s
  const auto rows_h = read_rows(coarse.out_dir + "/trajectory.csv", events_column);
  const auto rows_h2 = read_rows(fine.out_dir + "/trajectory.csv", events_column);
  std::optional<Reference> reference;
  if (!options.reference.empty()) reference.emplace(options.reference, model.coordinate_names());

  Summary s = fine;
  s.extrapolation = "richardson";
  s.status = first_failure(coarse, fine);
  s.h = h;
  s.out_dir = out_dir;
  s.steps = coarse.steps + fine.steps;
  s.passes_mean = s.steps ? (coarse.passes_mean * static_cast<double>(coarse.steps) +
                             fine.passes_mean * static_cast<double>(fine.steps)) /
                                static_cast<double>(s.steps)
                          : 0.0;
  s.passes_max = std::max(coarse.passes_max, fine.passes_max);
  s.nonconverged_steps = coarse.nonconverged_steps + fine.nonconverged_steps;
  s.max_cond_s = std::max(coarse.max_cond_s, fine.max_cond_s);
  s.messages = coarse.messages + fine.messages;
  s.bytes = coarse.bytes + fine.bytes;
  s.setup_time_s = coarse.setup_time_s + fine.setup_time_s;
  s.wall_time_s = coarse.wall_time_s + fine.wall_time_s;  // the two stepping loops, one after the other
  s.max_constraint_violation = 0.0;
  s.max_energy_drift.reset();
  s.trajectory_error_max.reset();
  s.trajectory_error_end.reset();

  {
    TrajectoryWriter writer(out_dir + "/trajectory.csv", model, energy);
    const std::vector<int>& row_ids = model.active_row_ids();
    std::optional<double> e0;
    for (const auto& [key, a] : rows_h) {
      const auto it = rows_h2.find(key);
      if (it == rows_h2.end()) continue;
      const Row& b = it->second;
      auto extrapolated = [&](int first, int count) {
        Eigen::VectorXd x(count);
        for (int i = 0; i < count; ++i) {
          const auto c = static_cast<std::size_t>(first + i);
          x[i] = (4.0 * b.cells[c] - a.cells[c]) / 3.0;
        }
        return x;
      };
      const double t = a.cells.front();
      const Eigen::VectorXd q = extrapolated(1, n), v = extrapolated(1 + n, n);
      const Eigen::VectorXd lambda_all = extrapolated(1 + 2 * n, m_all);
      Eigen::VectorXd lambda(static_cast<Eigen::Index>(row_ids.size()));
      for (std::size_t i = 0; i < row_ids.size(); ++i) lambda[static_cast<Eigen::Index>(i)] = lambda_all[row_ids[i]];
      const Eigen::VectorXd phi = model.phi(q, v, t);
      const double e = energy ? model.kinetic_energy(v) + model.potential_energy(q, t) : 0.0;
      if (energy) {
        if (!e0) e0 = e;
        s.max_energy_drift = std::max(s.max_energy_drift.value_or(0.0), std::abs(e - *e0));
      }
      if (phi.size()) s.max_constraint_violation = std::max(s.max_constraint_violation, phi.cwiseAbs().maxCoeff());
      if (reference) {
        const double err = reference->error(t, q);
        if (err >= 0) {
          s.trajectory_error_max = std::max(s.trajectory_error_max.value_or(0.0), err);
          s.trajectory_error_end = err;
        }
      }
      const auto passes = static_cast<int>(b.cells[static_cast<std::size_t>(1 + 2 * n + 2 * m_all + 1)]);
      const double cond = std::max(a.cells[static_cast<std::size_t>(events_column - 1)],
                                   b.cells[static_cast<std::size_t>(events_column - 1)]);
      writer.row(t, q, v, lambda, phi, row_ids, passes, cond, "", e);
    }
    writer.flush();
    if (options.plot) s.plot = plot_violation(out_dir, name + " " + settings.method + " (extrapolated)", writer.max_abs_phi_column());
    else s.plot = "skipped";
  }
  write_summary(out_dir + "/summary.json", s);
  return s;
}

}  // namespace stagger::coordinator
