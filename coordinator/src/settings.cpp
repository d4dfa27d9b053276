#include <cmath>
#include <sstream>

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

// Number of h-steps in `span`, which must be a whole multiple of h (to 1e-9 relative).
std::int64_t whole_steps(double span, double h, bool* ok) {
  const double ratio = span / h;
  const auto steps = static_cast<std::int64_t>(std::llround(ratio));
  *ok = std::abs(ratio - static_cast<double>(steps)) <= 1e-9 * std::max(1.0, ratio);
  return steps;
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
  bool ok = false;
  r.steps = whole_steps(r.end_time, r.h, &ok);
  if (!ok) bad(scene, "end_time", num(r.end_time) + " s is not a whole number of steps of " + num(r.h) + " s", o.end_time.has_value());

  r.tol = pick(o.tol, s.has_tol(), s.tol(), r.tol);
  if (!(r.tol >= 0.0) || !std::isfinite(r.tol)) bad(scene, "tol", "must be >= 0, got " + num(r.tol), o.tol.has_value());

  r.max_passes = o.max_passes ? *o.max_passes : (s.has_max_passes() ? s.max_passes() : r.max_passes);
  if (r.max_passes < 1) bad(scene, "max_passes", "must be >= 1 (1 = no iteration), got " + std::to_string(r.max_passes), o.max_passes.has_value());

  r.predictor = o.predictor ? *o.predictor : (s.has_predictor() ? s.predictor() : r.predictor);
  if (r.predictor < 0 || r.predictor > 3) bad(scene, "predictor", "must be 0..3, got " + std::to_string(r.predictor), o.predictor.has_value());

  const double interval = pick(o.output_interval, s.has_output_interval(), s.output_interval(), r.h);
  if (!(interval > 0.0)) bad(scene, "output_interval", "must be > 0 (s), got " + num(interval), o.output_interval.has_value());
  r.output_stride = whole_steps(interval, r.h, &ok);
  if (!ok || r.output_stride < 1) {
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

}  // namespace stagger::coordinator
