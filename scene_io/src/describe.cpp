// The conversion of a parsed scene (scene.proto) to the core's plain description, field by field.
#include "scene_io/scene.hpp"

namespace stagger::scene_model {

namespace {

desc::Vec2 vec(const scene::Vec2& v) { return {v.x(), v.y(), v.z()}; }

desc::RigidBody rigid(const scene::RigidBody& r) {
  desc::RigidBody out;
  out.mass = r.mass();
  const auto& j = r.inertia();
  out.inertia = desc::Inertia{j.xx(), j.yy(), j.zz(), j.xy(), j.xz(), j.yz()};
  out.position = vec(r.position());
  if (r.has_orientation()) {
    const auto& e = r.orientation();
    out.orientation = desc::Quaternion{e.w(), e.x(), e.y(), e.z()};
  }
  if (r.has_axis_angle()) out.axis_angle = desc::AxisAngle{vec(r.axis_angle().axis()), r.axis_angle().angle()};
  out.velocity = vec(r.velocity());
  out.angular_velocity = vec(r.angular_velocity());
  return out;
}

desc::PointRef point_ref(const scene::PointRef& r) {
  desc::PointRef out;
  out.body = r.body();
  out.point = r.point();
  if (r.has_at()) out.at = vec(r.at());
  if (r.has_at_t()) out.at_t = desc::Vec2Expression{r.at_t().x(), r.at_t().y(), r.at_t().z()};
  return out;
}

template <class Repeated>
auto list(const Repeated& repeated) {
  return std::vector<typename Repeated::value_type>(repeated.begin(), repeated.end());
}

template <class T>
std::optional<T> optional_field(bool has, const T& value) {
  return has ? std::optional<T>(value) : std::nullopt;
}

desc::Body body(const scene::Body& b) {
  desc::Body out;
  out.name = b.name();
  switch (b.kind_case()) {
    case scene::Body::kParticle: out.kind = desc::Particle{b.particle().mass()}; break;
    case scene::Body::kRotor:
      out.kind = desc::Rotor{b.rotor().inertia(), vec(b.rotor().pivot()), b.rotor().mass(), vec(b.rotor().com())};
      break;
    case scene::Body::kPlanar:
      out.kind = desc::PlanarBody{b.planar().mass(), b.planar().inertia(), b.planar().angle_first()};
      break;
    case scene::Body::kRigid: out.kind = rigid(b.rigid()); break;
    case scene::Body::KIND_NOT_SET: break;
  }
  for (const scene::Point& p : b.points()) out.points.push_back(desc::Point{p.name(), vec(p.local())});
  out.coordinate_names = list(b.coordinate_names());
  out.velocity_names = list(b.velocity_names());
  out.initial_position = list(b.initial_position());
  out.initial_velocity = list(b.initial_velocity());
  out.subsystem = b.subsystem();
  return out;
}

desc::Constraint constraint(const scene::Constraint& c) {
  desc::Constraint out;
  out.name = c.name();
  out.inactive = c.inactive();
  switch (c.kind_case()) {
    case scene::Constraint::kRevolute: {
      const auto& s = c.revolute();
      out.kind = desc::Revolute{point_ref(s.a()), point_ref(s.b()), optional_field(s.has_axis_a(), vec(s.axis_a())),
                                optional_field(s.has_axis_b(), vec(s.axis_b()))};
      break;
    }
    case scene::Constraint::kSpherical:
      out.kind = desc::Spherical{point_ref(c.spherical().a()), point_ref(c.spherical().b())};
      break;
    case scene::Constraint::kPrismatic: {
      const auto& s = c.prismatic();
      out.kind = desc::Prismatic{point_ref(s.a()), point_ref(s.b()), vec(s.axis_a()), vec(s.axis_b()), vec(s.normal_a()),
                                 vec(s.normal_b())};
      break;
    }
    case scene::Constraint::kCylindrical: {
      const auto& s = c.cylindrical();
      out.kind = desc::Cylindrical{point_ref(s.a()), point_ref(s.b()), vec(s.axis_a()), vec(s.axis_b())};
      break;
    }
    case scene::Constraint::kFixed: {
      const auto& s = c.fixed();
      out.kind = desc::Fixed{point_ref(s.a()), point_ref(s.b()), vec(s.axis_a()), vec(s.axis_b()), vec(s.normal_a()),
                             vec(s.normal_b())};
      break;
    }
    case scene::Constraint::kPointOnPlane: {
      const auto& s = c.point_on_plane();
      out.kind = desc::PointOnPlane{point_ref(s.a()), point_ref(s.b()), vec(s.normal())};
      break;
    }
    case scene::Constraint::kDrivenRotation: {
      const auto& s = c.driven_rotation();
      out.kind = desc::DrivenRotation{s.body_a(), s.body_b(), vec(s.axis_a()), vec(s.normal_a()), vec(s.normal_b()), s.expression()};
      break;
    }
    case scene::Constraint::kDrivenTranslation: {
      const auto& s = c.driven_translation();
      out.kind = desc::DrivenTranslation{point_ref(s.a()), point_ref(s.b()), vec(s.axis_a()), s.expression()};
      break;
    }
    case scene::Constraint::kUniversal: {
      const auto& s = c.universal();
      out.kind = desc::Universal{point_ref(s.a()), point_ref(s.b()), vec(s.axis_a()), vec(s.axis_b())};
      break;
    }
    case scene::Constraint::kPointOnLine: {
      const auto& s = c.point_on_line();
      out.kind = desc::PointOnLine{point_ref(s.point()), vec(s.line_point()), vec(s.direction()), s.line_body()};
      break;
    }
    case scene::Constraint::kDistance: {
      const auto& s = c.distance();
      const auto form = s.form() == scene::Distance::SCALED ? desc::Distance::Form::scaled : desc::Distance::Form::squared;
      out.kind = desc::Distance{point_ref(s.a()), point_ref(s.b()), s.length(), form};
      break;
    }
    case scene::Constraint::kAngleLock: {
      const auto& s = c.angle_lock();
      out.kind = desc::AngleLock{s.body_a(), s.body_b(), s.angle()};
      break;
    }
    case scene::Constraint::kDrivenAngle: {
      const auto& s = c.driven_angle();
      out.kind = desc::DrivenAngle{s.body_a(), s.body_b(), list(s.poly()), s.amplitude(), s.omega(), s.phase(), s.expression()};
      break;
    }
    case scene::Constraint::kKnifeEdge: out.kind = desc::KnifeEdge{c.knife_edge().body()}; break;
    case scene::Constraint::KIND_NOT_SET: break;
  }
  return out;
}

desc::Force force(const scene::Force& f) {
  desc::Force out;
  out.name = f.name();
  out.inactive = f.inactive();
  switch (f.kind_case()) {
    case scene::Force::kGravity: out.kind = desc::Gravity{vec(f.gravity().g())}; break;
    case scene::Force::kPointForce:
      out.kind = desc::PointForce{point_ref(f.point_force().point()), vec(f.point_force().force())};
      break;
    case scene::Force::kTorque:
      out.kind = desc::Torque{f.torque().body(), f.torque().torque(), vec(f.torque().moment()), f.torque().body_frame()};
      break;
    case scene::Force::kRotationalSpring: {
      const auto& s = f.rotational_spring();
      out.kind = desc::RotationalSpring{s.body_a(), s.body_b(), vec(s.axis_a()), vec(s.normal_a()), vec(s.normal_b()),
                                        s.stiffness(), s.damping(), s.rest_angle()};
      break;
    }
    case scene::Force::kSpring: {
      const auto& s = f.spring();
      out.kind = desc::Spring{point_ref(s.a()), point_ref(s.b()), s.stiffness(), s.damping(), s.rest_length()};
      break;
    }
    case scene::Force::kTorsionalSpring: {
      const auto& s = f.torsional_spring();
      out.kind = desc::TorsionalSpring{s.body_a(), s.body_b(), s.stiffness(), s.damping(), s.rest_angle()};
      break;
    }
    case scene::Force::KIND_NOT_SET: break;
  }
  return out;
}

desc::Event event(const scene::Event& e) {
  desc::Event out;
  out.name = e.name();
  if (e.has_when_angle_crosses()) {
    const auto& w = e.when_angle_crosses();
    out.when_angle_crosses = desc::AngleCrossing{w.body_a(), w.body_b(), w.value()};
  }
  out.add_constraints = list(e.add_constraints());
  out.release_constraints = list(e.release_constraints());
  out.add_forces = list(e.add_forces());
  out.remove_forces = list(e.remove_forces());
  return out;
}

desc::Solver solver(const scene::Solver& s) {
  desc::Solver out;
  out.step = optional_field(s.has_step(), s.step());
  out.end_time = optional_field(s.has_end_time(), s.end_time());
  out.output_interval = optional_field(s.has_output_interval(), s.output_interval());
  out.constraint_solver = optional_field(s.has_constraint_solver(), s.constraint_solver());
  out.eps = optional_field(s.has_eps(), s.eps());
  out.tol = optional_field(s.has_tol(), s.tol());
  out.max_passes = optional_field<int>(s.has_max_passes(), s.max_passes());
  out.predictor = optional_field<int>(s.has_predictor(), s.predictor());
  out.initial_tolerance = optional_field(s.has_initial_tolerance(), s.initial_tolerance());
  out.gamma = optional_field(s.has_gamma(), s.gamma());
  out.alpha = optional_field(s.has_alpha(), s.alpha());
  out.beta = optional_field(s.has_beta(), s.beta());
  out.max_violation = optional_field(s.has_max_violation(), s.max_violation());
  out.iteration = optional_field(s.has_iteration(), s.iteration());
  return out;
}

}  // namespace

SceneDescription describe(const scene::Scene& scene) {
  SceneDescription out;
  out.name = scene.name();
  out.description = scene.description();
  for (const auto& b : scene.bodies()) out.bodies.push_back(body(b));
  for (const auto& c : scene.constraints()) out.constraints.push_back(constraint(c));
  for (const auto& f : scene.forces()) out.forces.push_back(force(f));
  out.solver = solver(scene.solver());
  for (const auto& e : scene.events()) out.events.push_back(event(e));
  if (scene.has_assemble()) out.assemble = desc::Assemble{{scene.assemble().keep().begin(), scene.assemble().keep().end()}};
  return out;
}

SceneDescription LoadedScene::description() const { return describe(scene); }

}  // namespace stagger::scene_model
