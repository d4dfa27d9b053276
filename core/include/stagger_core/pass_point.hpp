// The point of one pass: what the displacement solver hands to the constraint solver.
#pragma once

#include <Eigen/Core>

namespace stagger::core {

/// The point of one pass (n each, time level n+1, iterate j): the dynamics module's answer to
/// predict, evaluate and apply (DynPoint on the wire).
struct PassPoint {
  Eigen::VectorXd q;       // qh: where Q (and, in the constraint solver, B and Phi) are evaluated
  Eigen::VectorXd v;       // vh
  Eigen::VectorXd w;       // free velocity hv + delta M^-1 Q(qh, vh)
  Eigen::VectorXd hq;      // q^n + delta v^n
  Eigen::VectorXd a_free;  // M^-1 Q(qh, vh)
};

}  // namespace stagger::core
