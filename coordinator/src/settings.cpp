#include <cmath>
#include <filesystem>
#include <sstream>
#include <vector>

#include "coordinator/run.hpp"
#include "stagger_core/error.hpp"

namespace stagger::coordinator {

namespace {

[[noreturn]] void bad(const scene_model::LoadedScene& scene, const char* field, const std::string& what,
                      bool from_flag) {
  if (from_flag) {
    std::string flag = field;
    for (char& c : flag) c = c == '_' ? '-' : c;
    throw Error(ErrorCode::bad_scene, "--" + flag + ": " + what);
  }
  scene_model::FieldPath path = scene_model::FieldPath{}.child("solver").child(field);
  throw Error(ErrorCode::bad_scene, scene.where(path) + ": " + path.str() + ": " + what);
}

std::string num(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

// The most steps a run may count: up to 2^53 the step index k and t = t0 + k h keep every step apart
// in a double (and k stays far from std::int64_t's end).
constexpr std::int64_t kMaxSteps = std::int64_t{1} << 53;

enum class StepCount { whole, not_whole, too_many };

// Number of h-steps in `span` (>= 0, h > 0) into *steps: a whole multiple of h (to 1e-9 relative) and at
// most kMaxSteps, else not_whole or too_many (*steps untouched: the ratio may be past any integer).
StepCount whole_steps(double span, double h, std::int64_t* steps) {
  const double ratio = span / h;
  if (!(ratio <= static_cast<double>(kMaxSteps))) return StepCount::too_many;
  *steps = static_cast<std::int64_t>(std::llround(ratio));
  const bool whole = std::abs(ratio - static_cast<double>(*steps)) <= 1e-9 * std::max(1.0, ratio);
  return whole ? StepCount::whole : StepCount::not_whole;
}

// what: "the step count T/h", "the output stride output_interval/h".
std::string too_many_steps(const char* what, double span, double h) {
  return std::string(what) + " = " + num(span) + " s / " + num(h) + " s = " + num(span / h) +
         " is too large: at most " + std::to_string(kMaxSteps) + " (2^53) steps";
}

}  // namespace

Settings resolve_settings(const scene_model::LoadedScene& scene, const Overrides& o) {
  const scene::Solver& s = scene.scene.solver();
  Settings r;
  if (o.method) r.method = *o.method;
  else if (s.has_constraint_solver()) r.method = s.constraint_solver();

  auto pick = [&](const std::optional<double>& flag, bool has, double value, double fallback) {
    return flag ? *flag : (has ? value : fallback);
  };
  r.eps = pick(o.eps, s.has_eps(), s.eps(), r.eps);
  if (!(r.eps >= 0.0) || !std::isfinite(r.eps)) bad(scene, "eps", "must be a finite value >= 0, got " + num(r.eps), o.eps.has_value());

  if (!o.h && !s.has_step()) bad(scene, "step", "the time step h is missing", false);
  r.h = pick(o.h, s.has_step(), s.step(), 0.0);
  if (!(r.h > 0.0) || !std::isfinite(r.h)) bad(scene, "step", "must be > 0 (s), got " + num(r.h), o.h.has_value());

  if (!o.end_time && !s.has_end_time()) bad(scene, "end_time", "the end time is missing", false);
  r.end_time = pick(o.end_time, s.has_end_time(), s.end_time(), 0.0);
  if (!(r.end_time >= 0.0) || !std::isfinite(r.end_time)) {
    bad(scene, "end_time", "must be >= 0 (s), got " + num(r.end_time), o.end_time.has_value());
  }
  r.rtol = pick(o.rtol, s.has_rtol(), s.rtol(), 0.0);
  if (!(r.rtol >= 0.0) || !(r.rtol < 1.0)) bad(scene, "rtol", "must be >= 0 and < 1 (0: fixed steps), got " + num(r.rtol), o.rtol.has_value());
  r.atol = pick(o.atol, s.has_atol(), s.atol(), r.rtol);
  if (!(r.atol >= 0.0) || !std::isfinite(r.atol)) bad(scene, "atol", "must be a finite value >= 0, got " + num(r.atol), o.atol.has_value());
  if (r.rtol == 0.0 && (o.atol || s.has_atol())) bad(scene, "atol", "goes with rtol (error-controlled steps)", o.atol.has_value());
  const bool controlled = r.rtol > 0.0;
  // With rtol from a flag the scene's eps, tol and max_passes were meant for its fixed steps.
  const bool scene_controlled = s.has_rtol() && !o.rtol;
  r.eps_given = o.eps.has_value() || (scene_controlled && s.has_eps());
  r.tol_given = o.tol.has_value() || (scene_controlled && s.has_tol());
  r.max_passes_given = o.max_passes.has_value() || (scene_controlled && s.has_max_passes());
  const StepCount count = controlled ? StepCount::whole : whole_steps(r.end_time, r.h, &r.steps);
  if (controlled) r.steps = 0;  // not known in advance
  if (count == StepCount::too_many) {
    // Name the flag that made T/h too large, if one did.
    const bool step_flag = o.h && !o.end_time;
    bad(scene, step_flag ? "step" : "end_time", too_many_steps("the step count T/h", r.end_time, r.h), o.h || o.end_time);
  }
  if (count == StepCount::not_whole) {
    bad(scene, "end_time", num(r.end_time) + " s is not a whole number of steps of " + num(r.h) + " s", o.end_time.has_value());
  }

  r.tol = pick(o.tol, s.has_tol(), s.tol(), r.tol);
  if (!(r.tol >= 0.0) || !std::isfinite(r.tol)) bad(scene, "tol", "must be >= 0, got " + num(r.tol), o.tol.has_value());

  r.max_passes = o.max_passes ? *o.max_passes : (s.has_max_passes() ? s.max_passes() : r.max_passes);
  if (r.max_passes < 1) bad(scene, "max_passes", "must be >= 1 (1 = no iteration), got " + std::to_string(r.max_passes), o.max_passes.has_value());

  r.predictor = o.predictor ? *o.predictor : (s.has_predictor() ? s.predictor() : r.predictor);
  if (r.predictor < 0 || r.predictor > 3) bad(scene, "predictor", "must be 0..3, got " + std::to_string(r.predictor), o.predictor.has_value());

  if (controlled && r.predictor != 1) {
    bad(scene, "predictor", "must be 1 with rtol: the predictor's difference from the trapezoid is the error estimate, got " +
                                std::to_string(r.predictor), o.predictor.has_value());
  }
  const double interval = pick(o.output_interval, s.has_output_interval(), s.output_interval(), r.h);
  if (!(interval > 0.0)) bad(scene, "output_interval", "must be > 0 (s), got " + num(interval), o.output_interval.has_value());
  r.output_interval = interval;
  const StepCount stride = controlled ? StepCount::whole : whole_steps(interval, r.h, &r.output_stride);
  if (stride == StepCount::too_many) {
    bad(scene, "output_interval", too_many_steps("the output stride output_interval/h", interval, r.h), o.output_interval.has_value());
  }
  if (stride == StepCount::not_whole || r.output_stride < 1) {
    bad(scene, "output_interval", num(interval) + " s is not a whole multiple of the step " + num(r.h) + " s", o.output_interval.has_value());
  }
  struct Gain {
    const char* field;
    const std::optional<double>& flag;
    bool has;
    double value;
    double* target;
  };
  for (const Gain& gain : {Gain{"gamma", o.gamma, s.has_gamma(), s.gamma(), &r.gamma},
                           Gain{"alpha", o.alpha, s.has_alpha(), s.alpha(), &r.alpha},
                           Gain{"beta", o.beta, s.has_beta(), s.beta(), &r.beta}}) {
    *gain.target = pick(gain.flag, gain.has, gain.value, *gain.target);
    if (!(*gain.target >= 0.0) || !std::isfinite(*gain.target)) {
      bad(scene, gain.field, "must be a finite value >= 0 (1/s), got " + num(*gain.target), gain.flag.has_value());
    }
  }
  const std::string iteration = o.iteration ? *o.iteration : (s.has_iteration() ? s.iteration() : "fixed-point");
  if (iteration != "fixed-point" && iteration != "newton") {
    bad(scene, "iteration", "must be fixed-point or newton, got '" + iteration + "'", o.iteration.has_value());
  }
  r.newton = iteration == "newton";
  if (r.newton && r.method == "augmented-lagrangian") {
    bad(scene, "iteration", "newton needs passes without memory; augmented-lagrangian updates lambda each pass",
        o.iteration.has_value());
  }
  r.max_violation = s.has_max_violation() ? s.max_violation() : r.max_violation;
  if (!(r.max_violation > 0.0)) bad(scene, "max_violation", "must be > 0", false);
  r.initial_tolerance = s.has_initial_tolerance() ? s.initial_tolerance() : r.initial_tolerance;
  if (!(r.initial_tolerance >= 0.0)) bad(scene, "initial_tolerance", "must be >= 0", false);
  return r;
}

namespace {

// A scene's or method's name as part of a file name: letters, digits, '-' and '_' stay, anything
// else ('/', '.', spaces, control characters) becomes '_', so the default output folder stays in results/.
std::string file_name_part(const std::string& name) {
  std::string out = name.empty() ? std::string("scene") : name;
  for (char& c : out) {
    const bool keep = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' || c == '_';
    if (!keep) c = '_';
  }
  return out;
}

// The files a run writes in its output folder (run.cpp, output.cpp, checkpoint.cpp).
constexpr const char* kRunOutputs[] = {"trajectory.csv", "summary.json", "scene.pbtxt", "checkpoint.pb", "checkpoint.pb.tmp",
                                       "messages.rec", "pids", ".lock", "constraint_violation.png", "constraint_violation.gp"};

// Whether two paths name one file: the same canonical path (symbolic links and "..", as far as the
// path exists), or one file under two names (hard links).
bool same_file(const std::filesystem::path& a, const std::filesystem::path& b) {
  std::error_code ec;
  const std::filesystem::path ca = std::filesystem::weakly_canonical(a, ec);
  const std::filesystem::path cb = std::filesystem::weakly_canonical(b, ec);
  if (!ca.empty() && ca == cb) return true;
  return std::filesystem::exists(a, ec) && std::filesystem::exists(b, ec) && std::filesystem::equivalent(a, b, ec);
}

}  // namespace

std::string output_dir(const RunOptions& options, const Settings& settings) {
  if (!options.out_dir.empty()) return options.out_dir;
  return "results/" + file_name_part(options.scene.scene.name()) + "-" + file_name_part(settings.method) +
         (options.extrapolate > 0 ? "-extrapolated" : "");
}

std::string extrapolation_run_dir(const std::string& out_dir, int j) {
  return out_dir + "/h" + (j ? std::to_string(1 << j) : std::string());
}

void check_trace(const RunOptions& options) {
  if (options.trace.empty()) return;
  auto refuse = [&](const std::string& what, const std::string& path, const char* why) {
    throw Error(ErrorCode::bad_scene, "--trace " + options.trace + ": is the same file as " + what + " " + path + "; " + why +
                                          ": give the trace another path");
  };
  const std::string dir = output_dir(options, resolve_settings(options.scene, options.overrides));
  std::vector<std::string> dirs{dir};
  for (int j = 0; j < options.extrapolate; ++j) dirs.push_back(extrapolation_run_dir(dir, j));
  for (const std::string& d : dirs) {
    for (const char* file : kRunOutputs) {
      const std::string path = d + "/" + file;
      if (same_file(options.trace, path)) refuse("the run's output", path, "both would be written into it");
    }
  }
  std::error_code ec;
  if (std::filesystem::is_regular_file(options.scene.source, ec) && same_file(options.trace, options.scene.source)) {
    refuse("the scene file", options.scene.source, "the trace would overwrite it");
  }
  if (!options.reference.empty() && same_file(options.trace, options.reference)) {
    refuse("the --reference CSV", options.reference, "the trace would overwrite it");
  }
}

}  // namespace stagger::coordinator
