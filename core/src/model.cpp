#include "stagger_core/model.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <variant>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>

#include "elements.hpp"
#include "stagger_core/error.hpp"

namespace stagger::scene_model {

namespace {

void require_positive(double value, const FieldPath& path, const char* unit) {
  if (!(value > 0.0) || !std::isfinite(value)) {
    throw SceneError(path, std::string("must be > 0 (") + unit + "), got " + std::to_string(value));
  }
}

// The principal axes of a rigid body's inertia J (body frame): J = V diag(lambda) V^T with V a rotation;
// V = I when J is diagonal, so that the velocities are about the body's own axes.
void principal_axes(const desc::Inertia& in, const FieldPath& path, BodyInfo& info) {
  Eigen::Matrix3d J;
  J << in.xx, in.xy, in.xz, in.xy, in.yy, in.yz, in.xz, in.yz, in.zz;
  if (!J.allFinite()) throw SceneError(path, "must be finite");
  if (in.xy == 0.0 && in.xz == 0.0 && in.yz == 0.0) {
    info.principal.setIdentity();
    info.principal_inertia = J.diagonal();
  } else {
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(J);
    info.principal = eig.eigenvectors();
    if (info.principal.determinant() < 0.0) info.principal.col(2) *= -1.0;
    info.principal_inertia = eig.eigenvalues();
  }
  const Eigen::Vector3d& d = info.principal_inertia;
  if (!(d.minCoeff() > 0.0)) {
    throw SceneError(path, "must be positive definite (kg m^2); its principal moments are " + std::to_string(d[0]) + ", " +
                               std::to_string(d[1]) + ", " + std::to_string(d[2]));
  }
  // A body's principal moments obey the triangle inequality (each at most the sum of the other two).
  if (d[0] > (d[1] + d[2]) * (1 + 1e-12) || d[1] > (d[0] + d[2]) * (1 + 1e-12) || d[2] > (d[0] + d[1]) * (1 + 1e-12)) {
    throw SceneError(path, "is not the inertia of a body: a principal moment exceeds the sum of the other two");
  }
}

void add_points(const desc::Body& b, const FieldPath& path, BodyInfo& info) {
  for (int k = 0; k < static_cast<int>(b.points.size()); ++k) {
    const desc::Point& p = b.points[static_cast<std::size_t>(k)];
    const FieldPath pp = path.child("points", k);
    if (p.name.empty()) throw SceneError(pp.child("name"), "a point needs a name");
    bool fresh = false;
    if (info.kind == BodyKind::rigid) {
      const Eigen::Vector3d local(p.local.x, p.local.y, p.local.z);
      if (!local.allFinite()) throw SceneError(pp.child("local"), "must be finite");
      fresh = info.points3.emplace(p.name, info.principal.transpose() * local).second;
    } else {
      const Eigen::Vector2d local(p.local.x, p.local.y);
      if (!local.allFinite()) throw SceneError(pp.child("local"), "must be finite");
      if (p.local.z != 0.0) throw SceneError(pp.child("local").child("z"), "z is for the points of rigid (spatial) bodies");
      if (info.kind == BodyKind::particle && local.norm() != 0.0) {
        throw SceneError(pp.child("local"), "a particle has no extent: its points must be at local (0, 0)");
      }
      fresh = info.points.emplace(p.name, local).second;
    }
    if (!fresh) throw SceneError(pp.child("name"), "duplicate point '" + p.name + "' on body '" + b.name + "'");
  }
}

std::shared_ptr<Layout> build_layout(const SceneDescription& scene) {
  auto layout = std::make_shared<Layout>();
  std::set<std::string> names;
  int first_planar = -1, first_rigid = -1;
  for (int i = 0; i < static_cast<int>(scene.bodies.size()); ++i) {
    const desc::Body& b = scene.bodies[static_cast<std::size_t>(i)];
    const FieldPath path = FieldPath{}.child("bodies", i);
    if (b.name.empty()) throw SceneError(path.child("name"), "a body needs a name");
    if (b.name == "ground") throw SceneError(path.child("name"), "'ground' is reserved for the fixed frame");
    if (!names.insert(b.name).second) throw SceneError(path.child("name"), "duplicate body name '" + b.name + "'");
    BodyInfo info;
    info.name = b.name;
    info.offset = layout->nq;
    info.voffset = layout->n;
    if (const auto* particle = std::get_if<desc::Particle>(&b.kind)) {
      info.kind = BodyKind::particle;
      info.ndof = 2;
      info.ix = info.offset;
      info.iy = info.offset + 1;
      require_positive(particle->mass, path.child("particle").child("mass"), "kg");
      info.mass = particle->mass;
    } else if (const auto* rotor = std::get_if<desc::Rotor>(&b.kind)) {
      info.kind = BodyKind::rotor;
      info.ndof = 1;
      info.ith = info.offset;
      require_positive(rotor->inertia, path.child("rotor").child("inertia"), "kg m^2");
      info.inertia = rotor->inertia;
      info.pivot = {rotor->pivot.x, rotor->pivot.y};
      if (!(rotor->mass >= 0.0) || !std::isfinite(rotor->mass)) {
        throw SceneError(path.child("rotor").child("mass"), "must be a finite value >= 0 (kg)");
      }
      if (!info.pivot.allFinite()) throw SceneError(path.child("rotor").child("pivot"), "must be finite");
      info.mass = rotor->mass;
      info.com = {rotor->com.x, rotor->com.y};
      if (!info.com.allFinite()) throw SceneError(path.child("rotor").child("com"), "must be finite");
    } else if (const auto* planar = std::get_if<desc::PlanarBody>(&b.kind)) {
      info.kind = BodyKind::planar;
      info.ndof = 3;
      // Coordinates (x, y, angle), or (angle, x, y) with angle_first (the paper's crank order).
      info.ith = planar->angle_first ? info.offset : info.offset + 2;
      info.ix = planar->angle_first ? info.offset + 1 : info.offset;
      info.iy = info.ix + 1;
      require_positive(planar->mass, path.child("planar").child("mass"), "kg");
      require_positive(planar->inertia, path.child("planar").child("inertia"), "kg m^2");
      info.mass = planar->mass;
      info.inertia = planar->inertia;
    } else if (const auto* rigid = std::get_if<desc::RigidBody>(&b.kind)) {
      info.kind = BodyKind::rigid;
      info.ndof = 6;
      info.nq = 7;
      require_positive(rigid->mass, path.child("rigid").child("mass"), "kg");
      info.mass = rigid->mass;
      principal_axes(rigid->inertia, path.child("rigid").child("inertia"), info);
    } else {
      throw SceneError(path, "body '" + b.name + "' has no kind (particle, rotor, planar or rigid)");
    }
    if (info.kind != BodyKind::rigid) info.nq = info.ndof;
    int& first = info.kind == BodyKind::rigid ? first_rigid : first_planar;
    if (first < 0) first = i;
    if (first_rigid >= 0 && first_planar >= 0) {
      const int other = std::min(first_rigid, first_planar);
      throw SceneError(path, "body '" + b.name + "' cannot join body '" + scene.bodies[static_cast<std::size_t>(other)].name +
                                 "': a scene is planar (particles, rotors, planar bodies) or spatial (rigid bodies), not both");
    }
    add_points(b, path, info);
    layout->nq += info.nq;
    layout->n += info.ndof;
    layout->body_index.emplace(info.name, static_cast<int>(layout->bodies.size()));
    layout->bodies.push_back(std::move(info));
  }
  if (layout->n == 0) throw SceneError(FieldPath{}.child("bodies"), "the scene has no bodies");
  layout->spatial = first_rigid >= 0;
  return layout;
}

// Every name becomes a column of trajectory.csv (t, the coordinates, the velocities, lambda_ and
// phi_ of every row, then the fixed columns): each must be a plain CSV field and appear once.
void check_column_names(const SceneDescription& scene, const std::vector<std::string>& coordinates,
                        const std::vector<std::string>& velocities, const std::vector<std::string>& rows,
                        const std::vector<int>& coordinate_body, const std::vector<int>& velocity_body,
                        const std::vector<int>& row_constraint) {
  std::map<std::string, std::string> used;  // column -> what it is
  for (const char* fixed : {"t", "max_abs_phi", "passes", "active_rows", "cond_s", "events", "energy"}) {
    used.emplace(fixed, "a column trajectory.csv writes itself");
  }
  auto take = [&](const std::string& column, const std::string& what, const FieldPath& path) {
    const std::string shown = "'" + column + "'";
    if (column.empty()) throw SceneError(path, "an empty name cannot be a column of trajectory.csv");
    for (char c : column) {
      if (c == ',' || c == '"' || static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
        throw SceneError(path, shown + " cannot be a column of trajectory.csv: no commas, quotes or control characters");
      }
    }
    const auto [it, fresh] = used.emplace(column, what);
    if (!fresh) throw SceneError(path, shown + " is a second column of trajectory.csv: it is already " + it->second);
  };
  auto body_path = [&](int b, const char* field, int k) {
    const desc::Body& body = scene.bodies[static_cast<std::size_t>(b)];
    const bool explicit_name = (std::string(field) == "coordinate_names" ? body.coordinate_names : body.velocity_names).size() != 0;
    const FieldPath p = FieldPath{}.child("bodies", b);
    return explicit_name ? p.child(field, k) : p.child("name");
  };
  auto take_all = [&](const std::vector<std::string>& names, const std::vector<int>& body_of, const char* what,
                      const char* field) {
    std::vector<int> first(scene.bodies.size(), -1);
    for (int j = 0; j < static_cast<int>(names.size()); ++j) {
      const int b = body_of[static_cast<std::size_t>(j)];
      int& f = first[static_cast<std::size_t>(b)];
      if (f < 0) f = j;
      take(names[static_cast<std::size_t>(j)], std::string("the name of ") + what + " " + std::to_string(j),
           body_path(b, field, j - f));
    }
  };
  take_all(coordinates, coordinate_body, "coordinate", "coordinate_names");
  take_all(velocities, velocity_body, "velocity", "velocity_names");
  for (const char* prefix : {"lambda_", "phi_"}) {
    for (std::size_t r = 0; r < rows.size(); ++r) {
      const FieldPath path = FieldPath{}.child("constraints", row_constraint[r]).child("name");
      take(prefix + rows[r], std::string("the ") + prefix + " column of row '" + rows[r] + "'", path);
    }
  }
}

}  // namespace

Model::Model(const SceneDescription& scene) {
  auto e = std::make_shared<Elements>();
  auto layout = build_layout(scene);
  e->layout = layout;
  n_ = layout->n;
  nq_ = layout->nq;
  e->mass.resize(n_);
  e->initial_q = Eigen::VectorXd::Zero(nq_);
  e->initial_v = Eigen::VectorXd::Zero(n_);
  for (int i = 0; i < static_cast<int>(scene.bodies.size()); ++i) {
    const desc::Body& b = scene.bodies[static_cast<std::size_t>(i)];
    const BodyInfo& info = layout->bodies[static_cast<std::size_t>(i)];
    const FieldPath path = FieldPath{}.child("bodies", i);
    if (info.kind == BodyKind::rigid) {
      rigid_body_state(b, info, path, *e);
      continue;
    }
    const int coordinate_names = static_cast<int>(b.coordinate_names.size());
    const int velocity_names = static_cast<int>(b.velocity_names.size());
    const int initial_position = static_cast<int>(b.initial_position.size());
    const int initial_velocity = static_cast<int>(b.initial_velocity.size());
    for (int k = 0; k < info.ndof; ++k) {
      const int j = info.offset + k;
      const bool angle = j == info.ith;
      e->mass[j] = angle ? info.inertia : info.mass;
      const std::string base = angle ? "theta" : (j == info.ix ? "x" : "y");
      const auto at = static_cast<std::size_t>(k);
      e->coordinate_names.push_back(coordinate_names > k ? b.coordinate_names[at] : info.name + "." + base);
      e->velocity_names.push_back(velocity_names > k ? b.velocity_names[at] : "d" + e->coordinate_names.back());
    }
    auto check_count = [&](int count, const char* field) {
      if (count != 0 && count != info.ndof) {
        throw SceneError(path.child(field), "body '" + info.name + "' has " + std::to_string(info.ndof) +
                                                " coordinates, got " + std::to_string(count) + " entries");
      }
    };
    check_count(coordinate_names, "coordinate_names");
    check_count(velocity_names, "velocity_names");
    check_count(initial_position, "initial_position");
    check_count(initial_velocity, "initial_velocity");
    for (int k = 0; k < initial_position; ++k) e->initial_q[info.offset + k] = b.initial_position[static_cast<std::size_t>(k)];
    for (int k = 0; k < initial_velocity; ++k) e->initial_v[info.offset + k] = b.initial_velocity[static_cast<std::size_t>(k)];
    // This body's entries only (the others are checked with their bodies): set-up stays linear in n.
    if (!e->initial_q.segment(info.offset, info.ndof).allFinite()) throw SceneError(path.child("initial_position"), "must be finite");
    if (!e->initial_v.segment(info.offset, info.ndof).allFinite()) throw SceneError(path.child("initial_velocity"), "must be finite");
  }
  e->inv_mass = e->mass.cwiseInverse();

  std::set<std::string> names;
  int all_rows = 0;
  for (int i = 0; i < static_cast<int>(scene.constraints.size()); ++i) {
    const desc::Constraint& c = scene.constraints[static_cast<std::size_t>(i)];
    const FieldPath path = FieldPath{}.child("constraints", i);
    if (c.name.empty()) throw SceneError(path.child("name"), "a constraint needs a name");
    if (!names.insert(c.name).second) throw SceneError(path.child("name"), "duplicate constraint name '" + c.name + "'");
    ConstraintEntry entry{c.name, make_constraint(*layout, c, path), all_rows};
    for (int r = 0; r < entry.element->rows(); ++r) {
      e->all_row_names.push_back(entry.element->rows() == 1 ? c.name : c.name + "." + std::to_string(r + 1));
    }
    all_rows += entry.element->rows();
    e->constraints.push_back(std::move(entry));
    e->initial_active.constraints.push_back(!c.inactive);
  }
  std::set<std::string> force_names;
  for (int i = 0; i < static_cast<int>(scene.forces.size()); ++i) {
    const desc::Force& f = scene.forces[static_cast<std::size_t>(i)];
    const FieldPath path = FieldPath{}.child("forces", i);
    if (!f.name.empty() && !force_names.insert(f.name).second) {
      throw SceneError(path.child("name"), "duplicate force name '" + f.name + "'");
    }
    e->forces.push_back(ForceEntry{f.name, make_force(*layout, f, path)});
    e->initial_active.forces.push_back(!f.inactive);
  }
  {
    std::vector<int> coordinate_body, velocity_body, row_constraint;
    for (int i = 0; i < static_cast<int>(layout->bodies.size()); ++i) {
      for (int k = 0; k < layout->bodies[static_cast<std::size_t>(i)].nq; ++k) coordinate_body.push_back(i);
      for (int k = 0; k < layout->bodies[static_cast<std::size_t>(i)].ndof; ++k) velocity_body.push_back(i);
    }
    for (int i = 0; i < static_cast<int>(e->constraints.size()); ++i) {
      for (int r = 0; r < e->constraints[static_cast<std::size_t>(i)].element->rows(); ++r) row_constraint.push_back(i);
    }
    check_column_names(scene, e->coordinate_names, e->velocity_names, e->all_row_names, coordinate_body, velocity_body,
                       row_constraint);
  }
  // A lock is a plastic impact, a release lets go: energy is not conserved across events.
  e->has_events = !scene.events.empty();
  elements_ = std::move(e);
  active_ = elements_->initial_active;
  rebuild();
  if (scene.assemble) assemble(*scene.assemble);
}

void Model::rebuild() {
  const Elements& e = *elements_;
  constraints_.clear();
  forces_.clear();
  row_offset_.clear();
  row_names_.clear();
  nonholonomic_.clear();
  row_ids_.clear();
  m_ = 0;
  conservative_ = !e.has_events;
  for (std::size_t i = 0; i < e.constraints.size(); ++i) {
    if (!active_.constraints[i]) continue;
    const ConstraintEntry& c = e.constraints[i];
    row_offset_.push_back(m_);
    for (int r = 0; r < c.element->rows(); ++r) {
      row_names_.push_back(e.all_row_names[static_cast<std::size_t>(c.first_row + r)]);
      row_ids_.push_back(c.first_row + r);
      nonholonomic_.push_back(c.element->nonholonomic());
    }
    if (c.element->rheonomic()) conservative_ = false;
    m_ += c.element->rows();
    constraints_.push_back(c.element);
  }
  for (std::size_t i = 0; i < e.forces.size(); ++i) {
    if (!active_.forces[i]) continue;
    if (!e.forces[i].element->conservative()) conservative_ = false;
    forces_.push_back(e.forces[i].element);
  }
}

void Model::set_active(const ActiveSet& active) {
  require_size("Model::set_active", "constraints", static_cast<long>(active.constraints.size()),
               static_cast<long>(elements_->constraints.size()));
  require_size("Model::set_active", "forces", static_cast<long>(active.forces.size()),
               static_cast<long>(elements_->forces.size()));
  active_ = active;
  rebuild();
}

bool Model::has_constraint(const std::string& name) const {
  for (const auto& c : elements_->constraints) {
    if (c.name == name) return true;
  }
  return false;
}

bool Model::has_force(const std::string& name) const {
  for (const auto& f : elements_->forces) {
    if (!f.name.empty() && f.name == name) return true;
  }
  return false;
}

ActiveSet Model::changed(const std::vector<std::string>& add_constraints, const std::vector<std::string>& release_constraints,
                         const std::vector<std::string>& add_forces, const std::vector<std::string>& remove_forces) const {
  ActiveSet out = active_;
  const Elements& e = *elements_;
  auto set_constraint = [&](const std::string& name, bool on) {
    for (std::size_t i = 0; i < e.constraints.size(); ++i) {
      if (e.constraints[i].name == name) {
        out.constraints[i] = on;
        return;
      }
    }
    throw SceneError(FieldPath{}.child("events"), "no constraint named '" + name + "'");
  };
  auto set_force = [&](const std::string& name, bool on) {
    for (std::size_t i = 0; i < e.forces.size(); ++i) {
      if (!e.forces[i].name.empty() && e.forces[i].name == name) {
        out.forces[i] = on;
        return;
      }
    }
    throw SceneError(FieldPath{}.child("events"), "no force named '" + name + "'");
  };
  for (const auto& name : add_constraints) set_constraint(name, true);
  for (const auto& name : release_constraints) set_constraint(name, false);
  for (const auto& name : add_forces) set_force(name, true);
  for (const auto& name : remove_forces) set_force(name, false);
  return out;
}

int Model::angle_coordinate(const std::string& body, const FieldPath& path) const {
  return elements_->layout->angle_index(body, path);
}

Eigen::Vector2d Model::point_position(const desc::PointRef& point, const Eigen::VectorXd& q, double t,
                                      const FieldPath& path) const {
  require_state("Model::point_position", q);
  const Layout& layout = *elements_->layout;
  if (layout.spatial) throw SceneError(path, "a spatial scene's points are 3-D (Model::point_position3)");
  return layout.position(layout.point(point, path), q, t);
}

Eigen::Vector3d Model::point_position3(const desc::PointRef& point, const Eigen::VectorXd& q, double t,
                                       const FieldPath& path) const {
  require_state("Model::point_position3", q);
  const Layout& layout = *elements_->layout;
  if (!layout.spatial) {
    const Eigen::Vector2d p = layout.position(layout.point(point, path), q, t);
    return {p.x(), p.y(), 0.0};
  }
  return layout.position3(layout.point3(point, path), q, t);
}

void Model::require_state(const char* where, const Eigen::VectorXd& q) const {
  require_size(where, "q", q.size(), nq_);
}

void Model::require_velocity(const char* where, const Eigen::VectorXd& v) const {
  require_size(where, "v", v.size(), n_);
}

bool Model::has_nonholonomic() const {
  for (bool nh : nonholonomic_) {
    if (nh) return true;
  }
  return false;
}

Eigen::VectorXd Model::Q(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const {
  require_state("Model::Q", q);
  require_velocity("Model::Q", v);
  Eigen::VectorXd out = Eigen::VectorXd::Zero(n_);
  for (const auto& f : forces_) f->add(q, v, t, out);
  if (elements_->layout->spatial) add_gyroscopic(v, out);
  return out;
}

Eigen::VectorXd Model::phi(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const {
  Eigen::VectorXd out(m_);
  phi_into(q, v, t, out);
  return out;
}

void Model::phi_into(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t, Eigen::VectorXd& out) const {
  require_state("Model::phi", q);
  require_velocity("Model::phi", v);
  out.resize(m_);
  for (std::size_t i = 0; i < constraints_.size(); ++i) {
    constraints_[i]->phi(q, v, t, out.segment(row_offset_[i], constraints_[i]->rows()));
  }
}

namespace {
class DenseSink final : public JacobianSink {
 public:
  explicit DenseSink(Eigen::MatrixXd& B) : B_(B) {}
  void add(int row, int col, double value) override { B_(row0 + row, col) += value; }

 private:
  Eigen::MatrixXd& B_;
};
class TripletSink final : public JacobianSink {
 public:
  explicit TripletSink(std::vector<Eigen::Triplet<double>>& out) : out_(out) {}
  void add(int row, int col, double value) override { out_.emplace_back(row0 + row, col, value); }

 private:
  std::vector<Eigen::Triplet<double>>& out_;
};
}  // namespace

Eigen::MatrixXd Model::B(const Eigen::VectorXd& q, double t) const {
  require_state("Model::B", q);
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(m_, n_);
  DenseSink sink(out);
  for (std::size_t i = 0; i < constraints_.size(); ++i) {
    sink.row0 = row_offset_[i];
    constraints_[i]->jacobian(q, t, sink);
  }
  return out;
}

std::vector<Eigen::Triplet<double>> Model::jacobian_triplets(const Eigen::VectorXd& q, double t) const {
  std::vector<Eigen::Triplet<double>> triplets;
  // Entries per row: up to 6 on two planar bodies; a spatial point row has 4 on each of two rigid bodies, a
  // rotation row up to 6 (reserved once: no reallocation while the elements write).
  triplets.reserve(static_cast<std::size_t>(m_) * (elements_->layout->spatial ? 8 : 6));
  TripletSink sink(triplets);
  for (std::size_t i = 0; i < constraints_.size(); ++i) {
    sink.row0 = row_offset_[i];
    constraints_[i]->jacobian(q, t, sink);
  }
  return triplets;
}

Eigen::SparseMatrix<double> Model::B_sparse(const Eigen::VectorXd& q, double t) const {
  require_state("Model::B_sparse", q);
  const std::vector<Eigen::Triplet<double>> triplets = jacobian_triplets(q, t);
  Eigen::SparseMatrix<double> out(m_, n_);
  out.setFromTriplets(triplets.begin(), triplets.end());  // duplicates are summed
  return out;
}

namespace {
// Writes the values of B into a kept pattern; a write that departs from it (another entry, or more of them)
// marks the pattern stale, and B is then rebuilt from triplets.
class SlotSink final : public JacobianSink {
 public:
  SlotSink(const std::vector<int>& row, const std::vector<int>& col, const std::vector<int>& slot, double* values)
      : row_(row), col_(col), slot_(slot), values_(values) {}
  void add(int row, int col, double value) override {
    if (stale_) return;
    if (next_ >= row_.size() || row_[next_] != row0 + row || col_[next_] != col) {
      stale_ = true;
      return;
    }
    values_[slot_[next_++]] += value;
  }
  bool matched() const { return !stale_ && next_ == row_.size(); }

 private:
  const std::vector<int>& row_;
  const std::vector<int>& col_;
  const std::vector<int>& slot_;
  double* values_;
  std::size_t next_ = 0;
  bool stale_ = false;
};
}  // namespace

const Eigen::SparseMatrix<double>& Model::B_sparse(const Eigen::VectorXd& q, double t, SparseWorkspace& ws) const {
  require_state("Model::B_sparse", q);
  Eigen::SparseMatrix<double>& B = ws.B_;
  if (B.rows() == m_ && B.cols() == n_ && B.isCompressed() && !ws.slot_.empty()) {
    std::fill(B.valuePtr(), B.valuePtr() + B.nonZeros(), 0.0);
    SlotSink sink(ws.row_, ws.col_, ws.slot_, B.valuePtr());
    for (std::size_t i = 0; i < constraints_.size(); ++i) {
      sink.row0 = row_offset_[i];
      constraints_[i]->jacobian(q, t, sink);
    }
    if (sink.matched()) return B;
  }
  // The pattern: B from triplets as B_sparse, then where each triplet landed (duplicates share a slot).
  const std::vector<Eigen::Triplet<double>> triplets = jacobian_triplets(q, t);
  B.resize(m_, n_);
  B.setFromTriplets(triplets.begin(), triplets.end());
  B.makeCompressed();
  ws.row_.resize(triplets.size());
  ws.col_.resize(triplets.size());
  ws.slot_.resize(triplets.size());
  for (std::size_t k = 0; k < triplets.size(); ++k) {
    const int r = triplets[k].row(), c = triplets[k].col();
    ws.row_[k] = r;
    ws.col_[k] = c;
    const int* begin = B.innerIndexPtr() + B.outerIndexPtr()[c];
    const int* end = B.innerIndexPtr() + B.outerIndexPtr()[c + 1];
    ws.slot_[k] = static_cast<int>(std::lower_bound(begin, end, r) - B.innerIndexPtr());
  }
  if (ws.slot_.empty()) ws.row_.clear();
  ++ws.builds_;
  return B;
}

Eigen::VectorXd Model::phi_t(const Eigen::VectorXd& q, double t) const {
  require_state("Model::phi_t", q);
  Eigen::VectorXd out = Eigen::VectorXd::Zero(m_);
  for (std::size_t i = 0; i < constraints_.size(); ++i) {
    constraints_[i]->phi_t(q, t, out.segment(row_offset_[i], constraints_[i]->rows()));
  }
  return out;
}

Eigen::VectorXd Model::g(const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) const {
  require_state("Model::g", q);
  require_velocity("Model::g", v);
  Eigen::VectorXd out(m_);
  for (std::size_t i = 0; i < constraints_.size(); ++i) {
    constraints_[i]->g(q, v, t, out.segment(row_offset_[i], constraints_[i]->rows()));
  }
  return out;
}

double Model::kinetic_energy(const Eigen::VectorXd& v) const {
  require_velocity("Model::kinetic_energy", v);
  return 0.5 * v.dot(elements_->mass.cwiseProduct(v));
}

double Model::potential_energy(const Eigen::VectorXd& q, double t) const {
  require_state("Model::potential_energy", q);
  double u = 0.0;
  for (const auto& f : forces_) u += f->potential(q, t);
  return u;
}

Eigen::VectorXd constraint_rate(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t,
                                Model::SparseWorkspace* ws) {
  if (model.m() == 0) return Eigen::VectorXd(0);
  Eigen::VectorXd rate;
  if (model.m() <= kDenseMaxRows) rate = model.B(q, t) * v;
  else if (ws != nullptr) rate = model.B_sparse(q, t, *ws) * v;
  else rate = model.B_sparse(q, t) * v;
  rate += model.phi_t(q, t);
  for (int r = 0; r < model.m(); ++r) {
    if (model.nonholonomic_rows()[static_cast<std::size_t>(r)]) rate[r] = 0.0;
  }
  return rate;
}

int constraint_rank(const Model& model, const Eigen::VectorXd& q, double t) {
  if (model.m() == 0) return 0;
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(model.B(q, t));
  const Eigen::VectorXd& s = svd.singularValues();
  int rank = 0;
  for (Eigen::Index i = 0; i < s.size(); ++i) rank += s[i] > 1e-9 * s[0] ? 1 : 0;
  return rank;
}

Eigen::MatrixXd schur(const Model& model, const Eigen::MatrixXd& B) {
  return B * model.inv_mass().asDiagonal() * B.transpose();
}

InitialState consistent_initial_state(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                                      double t) {
  const Eigen::VectorXd Q = model.Q(q, v, t);
  InitialState s;
  if (model.m() == 0) {
    s.a = model.inv_mass().cwiseProduct(Q);
    s.lambda.resize(0);
    return s;
  }
  if (model.m() > kDenseMaxRows) {
    // Large scenes: sparse S, sparse Cholesky (S must then be positive definite).
    const Eigen::SparseMatrix<double> B = model.B_sparse(q, t);
    const Eigen::SparseMatrix<double> S = B * model.inv_mass().asDiagonal() * B.transpose();
    const Eigen::VectorXd rhs = B * model.inv_mass().cwiseProduct(Q) + model.g(q, v, t);
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(S);
    if (ldlt.info() != Eigen::Success) {
      throw Error(ErrorCode::solver_failed, "consistent_initial_state: sparse factorization of S failed (dependent rows?)");
    }
    s.lambda = ldlt.solve(rhs);
    s.a = model.inv_mass().cwiseProduct(Q - B.transpose() * s.lambda);
    return s;
  }
  const Eigen::MatrixXd B = model.B(q, t);
  // Eliminating a: S lambda = B M^-1 Q + g; min-norm solution for rank-deficient S.
  const Eigen::MatrixXd S = schur(model, B);
  const Eigen::VectorXd rhs = B * model.inv_mass().cwiseProduct(Q) + model.g(q, v, t);
  s.lambda = Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd>(S).solve(rhs);
  s.a = model.inv_mass().cwiseProduct(Q - B.transpose() * s.lambda);
  return s;
}

namespace {
// -M^-1 B^T mu with S mu = rhs(B), S = B M^-1 B^T at (q, t): the M-orthogonal correction that removes rhs along
// the rows (a sparse LDLT above kDenseMaxRows rows, else the minimum-norm dense solve). `who` names the caller in
// the error of a failed factorization.
template <class Rhs>
Eigen::VectorXd schur_correction(const Model& model, const Eigen::VectorXd& q, double t, const Rhs& rhs, const char* who) {
  if (model.m() > kDenseMaxRows) {
    const Eigen::SparseMatrix<double> B = model.B_sparse(q, t);
    const Eigen::SparseMatrix<double> S = B * model.inv_mass().asDiagonal() * B.transpose();
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(S);
    if (ldlt.info() != Eigen::Success) {
      throw Error(ErrorCode::solver_failed, std::string(who) + ": sparse factorization of S failed (dependent rows?)");
    }
    const Eigen::VectorXd mu = ldlt.solve(rhs(B));
    return -model.inv_mass().cwiseProduct(B.transpose() * mu);
  }
  const Eigen::MatrixXd B = model.B(q, t);
  const Eigen::VectorXd mu = Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd>(schur(model, B)).solve(rhs(B));
  return -model.inv_mass().cwiseProduct(B.transpose() * mu);
}
}  // namespace

double project_position(const Model& model, Eigen::VectorXd& q, double t, double tol, int iterations) {
  if (model.m() == 0) return 0.0;
  const Eigen::VectorXd v0 = Eigen::VectorXd::Zero(model.n());  // Phi of the holonomic rows depends on q and t only
  auto holonomic_phi = [&]() {
    Eigen::VectorXd phi = model.phi(q, v0, t);
    for (int r = 0; r < model.m(); ++r) {
      if (model.nonholonomic_rows()[static_cast<std::size_t>(r)]) phi[r] = 0.0;
    }
    return phi;
  };
  Eigen::VectorXd phi = holonomic_phi();
  for (int j = 0; j < iterations && phi.lpNorm<Eigen::Infinity>() > tol; ++j) {
    model.integrate(q, schur_correction(model, q, t, [&](const auto&) { return phi; }, "project_position"), q);
    phi = holonomic_phi();
  }
  return phi.lpNorm<Eigen::Infinity>();
}

Eigen::VectorXd impact_velocity_change(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& v, double t) {
  if (model.m() == 0) return Eigen::VectorXd::Zero(model.n());
  return schur_correction(
      model, q, t, [&](const auto& B) { return Eigen::VectorXd(B * v + model.phi_t(q, t)); }, "impact_velocity_change");
}

}  // namespace stagger::scene_model
