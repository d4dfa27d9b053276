// The pass point and a step's commit on the wire: core::PassPoint <-> DynPoint, core::Commit's
// corrections -> the dq, dv, f fields of Predict, Commit and ConCommitted (empty stays empty).
#pragma once

#include "stagger/vectors.hpp"
#include "stagger_core/pass_point.hpp"
#include "stagger_core/stepper.hpp"
#include "stagger_proto/messages.pb.h"

namespace stagger::wire {

inline void put(const core::PassPoint& p, DynPoint* out) {
  put(p.q, out->mutable_q());
  put(p.v, out->mutable_v());
  put(p.w, out->mutable_w());
  put(p.hq, out->mutable_hq());
  put(p.a_free, out->mutable_a_free());
}

/// Into `out` (its storage reused); each field must have n entries, else bad_message naming it.
inline void get_into(const DynPoint& p, Eigen::Index n, core::PassPoint& out) {
  get_into(p.q(), n, "DynPoint.q", out.q);
  get_into(p.v(), n, "DynPoint.v", out.v);
  get_into(p.w(), n, "DynPoint.w", out.w);
  get_into(p.hq(), n, "DynPoint.hq", out.hq);
  get_into(p.a_free(), n, "DynPoint.a_free", out.a_free);
}

inline void put_corrections(const core::Commit& c, Doubles* dq, Doubles* dv, Doubles* f) {
  if (c.dq.size() != 0) put(c.dq, dq);
  if (c.dv.size() != 0) put(c.dv, dv);
  if (c.f.size() != 0) put(c.f, f);
}

}  // namespace stagger::wire
