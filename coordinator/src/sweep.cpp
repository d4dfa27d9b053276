// The sweep tool's grid as a library (coordinator/sweep.hpp).
#include "coordinator/sweep.hpp"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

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

SweepJobs::SweepJobs(const SweepOptions& o, SweepPeers peers)
    : o_(o), grid_(make_sweep_grid(o)), label_(grid_), peers_(std::move(peers)) {
  for (const auto& sc : o.scenes) loaded_.emplace(sc, scene_model::load_scene_file(sc));
}

void SweepJobs::check(std::size_t job) const {
  if (job < size()) return;
  throw std::out_of_range("job " + std::to_string(job) + " is out of range: this sweep has " + std::to_string(size()) +
                          " jobs, 0 to " + std::to_string(size() == 0 ? 0 : size() - 1) + " (" + std::to_string(o_.repeat) +
                          " repetitions of " + std::to_string(per_repeat()) + " runs)");
}

SweepRow SweepJobs::run(std::size_t job, const ModuleSetup& modules) const {
  check(job);
  const int repeat = static_cast<int>(job / per_repeat());
  const std::size_t k = job % per_repeat();
  if (k >= grid_.size()) return peers_.run(repeat, k - grid_.size());
  const SweepConfig& c = grid_[k];
  return run_sweep_config(o_, c, loaded_.at(c.scene_file), label_(c), repeat, job, modules);
}

SweepRow SweepJobs::describe(std::size_t job, const std::string& status) const {
  check(job);
  const int repeat = static_cast<int>(job / per_repeat());
  const std::size_t k = job % per_repeat();
  SweepRow row;
  if (k >= grid_.size()) {
    row = peers_.describe(repeat, k - grid_.size());
  } else {
    const SweepConfig& c = grid_[k];
    row = SweepRow{loaded_.at(c.scene_file).scene.name(), c.method, c.transport, c.iteration, label_(c), "", c.h, c.eps,
                   c.tol, c.rtol, c.max_passes, c.predictor, repeat, {}};
  }
  row.status = row.s.status = status;
  return row;
}

double SweepJobs::cost(std::size_t job) const {
  check(job);
  const std::size_t k = job % per_repeat();
  if (k >= grid_.size()) return std::numeric_limits<double>::infinity();
  const SweepConfig& c = grid_[k];
  const auto& solver = loaded_.at(c.scene_file).scene.solver();
  const double end_time = o_.end_time.value_or(solver.has_end_time() ? solver.end_time() : 1.0);
  const double runs = c.extrapolate > 0 ? static_cast<double>((1 << c.extrapolate) - 1) : 1.0;  // h, h/2, ...
  return runs * end_time / c.h;
}

std::vector<SweepRow> run_sweep_jobs(const SweepJobs& jobs, const std::string& out_dir, const ModuleSetup& modules,
                                     const std::function<void()>& tick) {
  fs::remove_all(out_dir + "/rows");  // a row left by an earlier sweep in this folder is not this sweep's
  fs::create_directories(out_dir + "/runs");
  std::vector<SweepRow> rows;
  for (std::size_t job = 0; job < jobs.size() && interrupt_signal() == 0; ++job) {
    rows.push_back(jobs.run(job, modules));
    write_sweep_row_file(out_dir, job, rows.back());
    if (tick) tick();
  }
  return rows;
}

std::vector<SweepRow> run_sweep(const SweepOptions& o, const ModuleSetup& modules, const SweepPeers& peers,
                                const std::function<void()>& tick) {
  return run_sweep_jobs(SweepJobs(o, peers), o.out, modules, tick);
}

std::string sweep_csv_header() {
  return "scene,method,label,transport,iteration,h,rtol,eps,tol,max_passes,predictor,repeat,status,steps,passes_mean,"
         "passes_max,nonconverged_steps,max_constraint_violation,max_energy_drift,trajectory_error_max,"
         "trajectory_error_end,wall_time_s,us_per_step,messages,bytes,max_cond_s,rejected_steps,h_min_used,h_max_used,"
         "min_h_steps";
}

std::string sweep_csv_line(const SweepRow& r) {
  const auto g = sweep_number;
  const double us = r.s.steps ? 1e6 * r.s.wall_time_s / static_cast<double>(r.s.steps) : 0.0;
  std::string status = r.status;
  std::replace(status.begin(), status.end(), ',', ';');
  std::replace(status.begin(), status.end(), '\n', ' ');
  std::ostringstream csv;
  csv << r.scene << ',' << r.method << ',' << r.label << ',' << r.transport << ',' << r.iteration << ',' << g(r.h) << ','
      << g(r.rtol) << ',' << g(r.eps) << ',' << g(r.tol) << ',' << r.max_passes << ',' << r.predictor << ',' << r.repeat
      << ',' << status << ',' << r.s.steps << ',' << g(r.s.passes_mean) << ',' << r.s.passes_max << ','
      << r.s.nonconverged_steps << ',' << g(r.s.max_constraint_violation) << ',' << opt(r.s.max_energy_drift) << ','
      << opt(r.s.trajectory_error_max) << ',' << opt(r.s.trajectory_error_end) << ',' << g(r.s.wall_time_s) << ',' << g(us)
      << ',' << r.s.messages << ',' << r.s.bytes << ',' << g(r.s.max_cond_s) << ',' << r.s.rejected_steps << ','
      << g(r.s.h_min_used) << ',' << g(r.s.h_max_used) << ',' << r.s.min_h_steps;
  return csv.str();
}

void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows) {
  std::ofstream csv(path);
  csv << sweep_csv_header() << '\n';
  for (const SweepRow& r : rows) csv << sweep_csv_line(r) << '\n';
  if (!csv) throw Error(ErrorCode::io, path + ": could not be written");
}

void write_sweep_row_file(const std::string& out_dir, std::size_t job, const SweepRow& row) {
  const std::string dir = out_dir + "/rows", path = dir + "/" + std::to_string(job) + ".csv";
  fs::create_directories(dir);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp);
    f << sweep_csv_header() << '\n' << sweep_csv_line(row) << '\n';
    if (!f) throw Error(ErrorCode::io, tmp + ": could not be written");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);  // whole or absent: a merge never reads half a row
  if (ec) throw Error(ErrorCode::io, path + ": could not be written (" + ec.message() + ")");
}

SweepMerge merge_sweep_rows(const std::string& out_dir, std::size_t jobs) {
  SweepMerge merge;
  std::string lines;
  for (std::size_t job = 0; job < jobs; ++job) {
    const std::string path = out_dir + "/rows/" + std::to_string(job) + ".csv";
    std::ifstream in(path);
    if (!in) {
      merge.missing.push_back(job);
      continue;
    }
    std::string header, line, extra;
    std::getline(in, header);
    std::getline(in, line);
    while (extra.empty() && std::getline(in, extra)) {
    }
    if (header != sweep_csv_header()) {
      throw Error(ErrorCode::io, path + ": its first line is not sweep.csv's header (a row file of another version of sweep?)");
    }
    if (line.empty() || !extra.empty()) throw Error(ErrorCode::io, path + ": expected one row under the header");
    lines += line + '\n';
    ++merge.rows;
  }
  const std::string path = out_dir + "/sweep.csv";
  std::ofstream csv(path);
  csv << sweep_csv_header() << '\n' << lines;
  if (!csv) throw Error(ErrorCode::io, path + ": could not be written");
  return merge;
}

namespace {

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::stringstream ss(line);
  while (std::getline(ss, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

// Row `cells` (sweep.csv's columns, in order) into a SweepRow; throws std::invalid_argument naming a bad cell.
SweepRow parse_row(const std::vector<std::string>& cells, const std::vector<std::string>& names) {
  auto number = [&](std::size_t i) {
    char* end = nullptr;
    const double x = std::strtod(cells[i].c_str(), &end);
    if (cells[i].empty() || *end != '\0') throw std::invalid_argument(names[i] + " is '" + cells[i] + "', not a number");
    return x;
  };
  auto optional = [&](std::size_t i) { return cells[i].empty() ? std::optional<double>() : number(i); };
  auto whole = [&](std::size_t i) { return static_cast<std::int64_t>(number(i)); };
  SweepRow r;
  r.scene = cells[0], r.method = cells[1], r.label = cells[2], r.transport = cells[3], r.iteration = cells[4];
  r.h = number(5), r.rtol = number(6), r.eps = number(7), r.tol = number(8);
  r.max_passes = static_cast<int>(whole(9)), r.predictor = static_cast<int>(whole(10)), r.repeat = static_cast<int>(whole(11));
  r.status = r.s.status = cells[12];
  r.s.steps = whole(13), r.s.passes_mean = number(14), r.s.passes_max = static_cast<int>(whole(15));
  r.s.nonconverged_steps = whole(16), r.s.max_constraint_violation = number(17);
  r.s.max_energy_drift = optional(18), r.s.trajectory_error_max = optional(19), r.s.trajectory_error_end = optional(20);
  r.s.wall_time_s = number(21);  // 22: us_per_step, derived
  r.s.messages = static_cast<std::uint64_t>(number(23)), r.s.bytes = static_cast<std::uint64_t>(number(24));
  r.s.max_cond_s = number(25), r.s.rejected_steps = whole(26), r.s.h_min_used = number(27), r.s.h_max_used = number(28);
  r.s.min_h_steps = whole(29);
  return r;
}

}  // namespace

std::vector<SweepRow> read_sweep_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::io, path + ": cannot be read");
  std::string line;
  std::getline(in, line);
  if (line != sweep_csv_header()) throw Error(ErrorCode::io, path + ": its first line is not sweep.csv's header");
  const std::vector<std::string> names = split_csv(line);
  std::vector<SweepRow> rows;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const std::vector<std::string> cells = split_csv(line);
    const std::string where = path + " line " + std::to_string(number);
    if (cells.size() != names.size()) {
      throw Error(ErrorCode::io, where + ": " + std::to_string(cells.size()) + " cells, expected " + std::to_string(names.size()));
    }
    try {
      rows.push_back(parse_row(cells, names));
    } catch (const std::invalid_argument& e) {
      throw Error(ErrorCode::io, where + ": " + e.what());
    }
  }
  return rows;
}

}  // namespace stagger::coordinator
