// The constraint solver's configuration: one struct with one set of defaults, which the
// coordinator resolves from the scene's solver block and the flags, the handshake carries to the
// modules (wire::SolverConfig, docs/protocol.md) and the solvers and the stepper read.
#pragma once

#include <string>

namespace stagger::core {

inline constexpr double kDefaultEps = 1e-8;    // penalty parameter (units of Phi per unit of lambda)
inline constexpr double kDefaultGamma = 10.0;  // Baumgarte gain, Eq. (14)/(19), nonholonomic Eq. (12) (1/s)
inline constexpr double kDefaultAlpha = 30.0;  // second-order Baumgarte: Phi_dd + 2 alpha Phi_d + beta^2 Phi = 0 (1/s)
inline constexpr double kDefaultBeta = 30.0;   // (1/s)
inline constexpr double kDefaultTol = 1e-10;   // pass tolerance on max |Phi^(j) - Phi^(j-1)|
inline constexpr int kDefaultMaxPasses = 30;
inline constexpr int kDefaultPredictor = 1;

struct SolverConfig {
  std::string method = "staggered";  // constraint::methods(), or a module of one's own's name
  double eps = kDefaultEps;
  double gamma = kDefaultGamma;
  double alpha = kDefaultAlpha;
  double beta = kDefaultBeta;
  double tol = kDefaultTol;
  int max_passes = kDefaultMaxPasses;  // 1: one pass, no iteration
  int predictor = kDefaultPredictor;   // 0..3
  // Error-controlled runs: an event that changes the rows restarts the step's state at the committed q
  // (plastic impact on the new rows, consistent a and lambda, lambda_d = 0; docs/method.md 5.12).
  bool restart_at_events = false;
};

}  // namespace stagger::core
