// The sweep tool's grid as a library (coordinator/sweep.hpp).
#include "coordinator/sweep.hpp"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>

#include "stagger_core/error.hpp"

namespace stagger::coordinator {

namespace fs = std::filesystem;

namespace {

std::string opt(const std::optional<double>& x) { return x ? sweep_number(*x) : ""; }

}  // namespace

std::string sweep_number(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

std::vector<SweepConfig> make_sweep_grid(const SweepOptions& o) {
  std::vector<SweepConfig> grid;
  for (const auto& sc : o.scenes)
    for (const auto& m : o.methods)
      for (double h : o.steps)
        for (double e : o.eps_list)
          for (double t : o.tols)
            for (int p : o.passes)
              for (int pr : o.predictors)
                for (const auto& it : o.iterations)
                  for (const auto& tr : o.transports)
                    for (int x : o.extrapolations)
                      for (double rt : o.rtols) grid.push_back({sc, m, tr, it, h, e, t, p, pr, x, rt});
  return grid;
}

SweepLabeller::SweepLabeller(const std::vector<SweepConfig>& grid) {
  auto varies = [&](auto member) {
    for (const auto& c : grid) {
      if (!(c.*member == grid.front().*member)) return true;
    }
    return false;
  };
  eps_ = varies(&SweepConfig::eps);
  tol_ = varies(&SweepConfig::tol);
  pass_ = varies(&SweepConfig::max_passes);
  pred_ = varies(&SweepConfig::predictor);
  it_ = varies(&SweepConfig::iteration);
  tr_ = varies(&SweepConfig::transport);
  h_ = varies(&SweepConfig::h);
}

std::string SweepLabeller::operator()(const SweepConfig& c) const {
  const auto g = sweep_number;
  std::string label = c.method;
  if (eps_) label += " eps=" + g(c.eps);
  if (tol_) label += " tol=" + g(c.tol);
  if (pass_) label += c.max_passes == 1 ? " 1-pass" : " passes<=" + std::to_string(c.max_passes);
  if (pred_) label += " pred" + std::to_string(c.predictor);
  if (it_) label += " " + c.iteration;
  if (tr_) label += " " + c.transport;
  if (c.extrapolate) label += " extrapolated x" + std::to_string(c.extrapolate);
  if (c.rtol > 0.0) label += std::string(" error-controlled") + (h_ ? " h0=" + g(c.h) : "");
  return label;
}

std::string sweep_reference(const SweepOptions& o, const std::string& name) {
  const std::string path = o.reference_dir + "/ref_" + name + ".csv";
  return fs::exists(path) ? path : std::string();
}

SweepRow run_sweep_config(const SweepOptions& o, const SweepConfig& c, const scene_model::LoadedScene& scene,
                          const std::string& label, int repeat, std::size_t index, const ModuleSetup& modules) {
  RunOptions r;
  r.scene = scene;
  const bool controlled = c.rtol > 0.0;
  r.overrides.method = c.method;
  if (!controlled || o.step_given) r.overrides.h = c.h;
  if (!controlled || o.eps_given) r.overrides.eps = c.eps;
  if (!controlled || o.tol_given) r.overrides.tol = c.tol;
  if (!controlled || o.passes_given) r.overrides.max_passes = c.max_passes;
  if (controlled) r.overrides.rtol = c.rtol;
  r.overrides.predictor = c.predictor;
  r.overrides.iteration = c.iteration;
  r.overrides.end_time = o.end_time;
  r.overrides.output_interval = controlled ? 0.01 : std::max(c.h, 0.01);  // the rows of tests/reference/
  r.transport = c.transport;
  r.extrapolate = c.extrapolate;
  r.reference = sweep_reference(o, scene.scene.name());
  r.out_dir = o.out + "/runs/" + std::to_string(index);
  r.plot = false;
  r.progress = false;
  if (modules) modules(r);
  SweepRow row{scene.scene.name(), c.method, c.transport, c.iteration, label, "", c.h, c.eps, c.tol, c.rtol,
               c.max_passes, c.predictor, repeat, {}};
  try {
    row.s = run(r);
    if (controlled) {  // what the run used: the first step, and eps, tol and max passes as chosen from rtol
      row.h = row.s.h;
      row.eps = row.s.eps;
      row.tol = row.s.tol;
      row.max_passes = row.s.max_passes;
    }
  } catch (const Error& e) {
    row.s.status = e.what();  // this configuration is refused (e.g. --extrapolate with events); the sweep goes on
  }
  row.status = row.s.status;
  return row;
}

std::vector<SweepRow> run_sweep(const SweepOptions& o, const ModuleSetup& modules,
                                const std::function<void(int, std::vector<SweepRow>&)>& after_repeat,
                                const std::function<void()>& tick) {
  const std::vector<SweepConfig> grid = make_sweep_grid(o);
  const SweepLabeller label(grid);
  std::map<std::string, scene_model::LoadedScene> loaded;
  for (const auto& sc : o.scenes) loaded.emplace(sc, scene_model::load_scene_file(sc));
  fs::create_directories(o.out + "/runs");
  std::vector<SweepRow> rows;
  for (int r = 0; r < o.repeat && interrupt_signal() == 0; ++r) {
    for (const SweepConfig& c : grid) {
      if (interrupt_signal() != 0) break;
      rows.push_back(run_sweep_config(o, c, loaded.at(c.scene_file), label(c), r, rows.size(), modules));
      if (tick) tick();
    }
    if (after_repeat && interrupt_signal() == 0) after_repeat(r, rows);
  }
  return rows;
}

void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows) {
  const auto g = sweep_number;
  std::ofstream csv(path);
  csv << "scene,method,label,transport,iteration,h,rtol,eps,tol,max_passes,predictor,repeat,status,steps,passes_mean,"
         "passes_max,nonconverged_steps,max_constraint_violation,max_energy_drift,trajectory_error_max,"
         "trajectory_error_end,wall_time_s,us_per_step,messages,bytes,max_cond_s,rejected_steps,h_min_used,h_max_used,"
         "min_h_steps\n";
  for (const SweepRow& r : rows) {
    const double us = r.s.steps ? 1e6 * r.s.wall_time_s / static_cast<double>(r.s.steps) : 0.0;
    std::string status = r.status;
    std::replace(status.begin(), status.end(), ',', ';');
    csv << r.scene << ',' << r.method << ',' << r.label << ',' << r.transport << ',' << r.iteration << ',' << g(r.h)
        << ',' << g(r.rtol) << ',' << g(r.eps) << ',' << g(r.tol) << ',' << r.max_passes << ',' << r.predictor << ','
        << r.repeat << ',' << status << ',' << r.s.steps << ',' << g(r.s.passes_mean) << ',' << r.s.passes_max << ','
        << r.s.nonconverged_steps << ',' << g(r.s.max_constraint_violation) << ',' << opt(r.s.max_energy_drift) << ','
        << opt(r.s.trajectory_error_max) << ',' << opt(r.s.trajectory_error_end) << ',' << g(r.s.wall_time_s) << ','
        << g(us) << ',' << r.s.messages << ',' << r.s.bytes << ',' << g(r.s.max_cond_s) << ',' << r.s.rejected_steps << ','
        << g(r.s.h_min_used) << ',' << g(r.s.h_max_used) << ',' << r.s.min_h_steps << '\n';
  }
}

}  // namespace stagger::coordinator
