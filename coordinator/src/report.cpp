#include "report.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <Eigen/Core>

#include "output.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/model.hpp"

namespace stagger::coordinator {

namespace {

namespace desc = scene_model::desc;

// A number for JSON with `digits` significant digits; null where it is not finite.
std::string num(double x, int digits = 6) {
  if (!std::isfinite(x)) return "null";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", digits, x);
  return buf;
}

// A number in words (the summary): 3 significant digits.
std::string words(double x) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.3g", x);
  return buf;
}

std::vector<std::string> split(const std::string& text, char separator) {
  std::vector<std::string> out;
  std::string cell;
  std::stringstream in(text);
  while (std::getline(in, cell, separator)) out.push_back(cell);
  if (!text.empty() && text.back() == separator) out.emplace_back();
  if (text.empty()) out.emplace_back();
  return out;
}

template <typename T, typename F>
std::string json_array(const std::vector<T>& items, F&& format) {
  std::string out = "[";
  for (std::size_t i = 0; i < items.size(); ++i) out += (i ? "," : "") + format(items[i]);
  return out + "]";
}

// ---- the picture: the points to track and the shapes drawn between them ----

// The scene's picture: every point a shape needs (tracked per frame), and the shapes as JSON objects.
struct Picture {
  std::vector<desc::PointRef> points;
  std::vector<std::string> labels;          // "body.point", "body" (its origin), "ground(x, y)"
  std::map<std::string, int> index;         // label -> points index
  std::vector<std::string> shapes;          // JSON objects
  std::map<std::string, int> constraint_id, force_id;  // name -> index in the scene
};

bool is_ground(const std::string& body) { return body.empty() || body == "ground"; }

int track(Picture& p, const desc::PointRef& ref) {
  std::string label;
  if (is_ground(ref.body) && ref.at_t) {
    label = "ground(" + ref.at_t->x + ", " + ref.at_t->y + ")";  // a moving point: its path
  } else if (is_ground(ref.body)) {
    const desc::Vec2 at = ref.at.value_or(desc::Vec2{});
    label = "ground(" + num(at.x, 9) + ", " + num(at.y, 9) + ")";
  } else {
    label = ref.point.empty() ? ref.body : ref.body + "." + ref.point;
  }
  const auto found = p.index.find(label);
  if (found != p.index.end()) return found->second;
  p.index.emplace(label, static_cast<int>(p.points.size()));
  p.points.push_back(ref);
  p.labels.push_back(label);
  if (is_ground(ref.body)) p.shapes.push_back("{\"type\":\"ground\",\"p\":" + std::to_string(p.points.size() - 1) + "}");
  return static_cast<int>(p.points.size()) - 1;
}

int track_body(Picture& p, const std::string& body, const std::string& point = "") {
  desc::PointRef ref;
  ref.body = is_ground(body) ? "" : body;
  ref.point = point;
  if (is_ground(body)) ref.at = desc::Vec2{};
  return track(p, ref);
}

void add_bodies(Picture& p, const desc::Scene& scene) {
  for (const desc::Body& body : scene.bodies) {
    const bool rotor = std::holds_alternative<desc::Rotor>(body.kind);
    const bool particle = std::holds_alternative<desc::Particle>(body.kind);
    std::vector<int> drawn;
    const int origin = track_body(p, body.name);
    // A rotor from its pivot, a planar body through its named points (from its centre with one), a particle as a dot.
    if (rotor || particle || body.points.size() < 2) drawn.push_back(origin);
    if (!particle) {
      for (const desc::Point& point : body.points) drawn.push_back(track_body(p, body.name, point.name));
    }
    const char* kind = rotor ? "rotor" : particle ? "particle" : "planar";
    p.shapes.push_back("{\"type\":\"body\",\"name\":" + json_quote(body.name) + ",\"kind\":\"" + kind + "\",\"pts\":" +
                       json_array(drawn, [](int i) { return std::to_string(i); }) + ",\"closed\":" +
                       (drawn.size() >= 3 ? "true" : "false") + "}");
    if (rotor) {
      // Its pivot is fixed in the ground.
      p.shapes.push_back("{\"type\":\"ground\",\"p\":" + std::to_string(origin) + "}");
      p.shapes.push_back("{\"type\":\"pivot\",\"name\":" + json_quote(body.name) + ",\"p\":" + std::to_string(origin) + "}");
    }
  }
}

// The point where two bodies meet (a revolute between them), else body_b's origin: where a lock or a
// torsional spring between them is drawn.
int joint_between(Picture& p, const desc::Scene& scene, const std::string& a, const std::string& b) {
  auto same = [](const std::string& x, const std::string& y) { return (is_ground(x) && is_ground(y)) || x == y; };
  for (const desc::Constraint& c : scene.constraints) {
    const auto* rev = std::get_if<desc::Revolute>(&c.kind);
    if (!rev) continue;
    if ((same(rev->a.body, a) && same(rev->b.body, b)) || (same(rev->a.body, b) && same(rev->b.body, a))) {
      return track(p, is_ground(rev->a.body) ? rev->b : rev->a);
    }
  }
  return track_body(p, is_ground(b) ? a : b);
}

std::string head(const char* type, const std::string& name, const char* id_key, int id) {
  return std::string("{\"type\":\"") + type + "\",\"name\":" + json_quote(name) + ",\"" + id_key + "\":" + std::to_string(id);
}

std::string idx(const char* key, int i) { return std::string(",\"") + key + "\":" + std::to_string(i); }

void add_constraints(Picture& p, const desc::Scene& scene) {
  for (std::size_t k = 0; k < scene.constraints.size(); ++k) {
    const desc::Constraint& c = scene.constraints[k];
    const int id = static_cast<int>(k);
    p.constraint_id[c.name] = id;
    if (const auto* rev = std::get_if<desc::Revolute>(&c.kind)) {
      p.shapes.push_back(head("revolute", c.name, "c", id) + idx("a", track(p, rev->a)) + idx("b", track(p, rev->b)) + "}");
    } else if (const auto* ball = std::get_if<desc::Spherical>(&c.kind)) {
      p.shapes.push_back(head("revolute", c.name, "c", id) + idx("a", track(p, ball->a)) + idx("b", track(p, ball->b)) + "}");
    } else if (const auto* hooke = std::get_if<desc::Universal>(&c.kind)) {
      p.shapes.push_back(head("revolute", c.name, "c", id) + idx("a", track(p, hooke->a)) + idx("b", track(p, hooke->b)) + "}");
    } else if (const auto* line = std::get_if<desc::PointOnLine>(&c.kind); line && !is_ground(line->line_body)) {
      // A line fixed in a body: drawn as a segment from the point to that body's origin (the page draws ground lines only).
      p.shapes.push_back(head("distance", c.name, "c", id) + idx("a", track(p, line->point)) +
                         idx("b", track_body(p, line->line_body)) + "}");
    } else if (line) {
      p.shapes.push_back(head("slider", c.name, "c", id) + idx("p", track(p, line->point)) + ",\"line\":[" +
                         num(line->line_point.x, 9) + "," + num(line->line_point.y, 9) + "," + num(line->direction.x, 9) +
                         "," + num(line->direction.y, 9) + "]}");
    } else if (const auto* dist = std::get_if<desc::Distance>(&c.kind)) {
      p.shapes.push_back(head("distance", c.name, "c", id) + idx("a", track(p, dist->a)) + idx("b", track(p, dist->b)) + "}");
    } else if (const auto* lock = std::get_if<desc::AngleLock>(&c.kind)) {
      p.shapes.push_back(head("lock", c.name, "c", id) + idx("p", joint_between(p, scene, lock->body_a, lock->body_b)) + "}");
    } else if (const auto* driven = std::get_if<desc::DrivenAngle>(&c.kind)) {
      p.shapes.push_back(head("driven", c.name, "c", id) + idx("p", joint_between(p, scene, driven->body_a, driven->body_b)) +
                         "}");
    } else if (const auto* knife = std::get_if<desc::KnifeEdge>(&c.kind)) {
      // The blade along the body's x axis (its angle per frame: run_report_json's "angles").
      p.shapes.push_back(head("knife", c.name, "c", id) + idx("p", track_body(p, knife->body)) + "}");
    }
  }
}

void add_forces(Picture& p, const desc::Scene& scene) {
  for (std::size_t k = 0; k < scene.forces.size(); ++k) {
    const desc::Force& f = scene.forces[k];
    const int id = static_cast<int>(k);
    p.force_id[f.name] = id;
    if (const auto* spring = std::get_if<desc::Spring>(&f.kind)) {
      p.shapes.push_back(head("spring", f.name, "f", id) + idx("a", track(p, spring->a)) + idx("b", track(p, spring->b)) + "}");
    } else if (const auto* torsion = std::get_if<desc::TorsionalSpring>(&f.kind)) {
      p.shapes.push_back(head("torsion", f.name, "f", id) +
                         idx("p", joint_between(p, scene, torsion->body_a, torsion->body_b)) + "}");
    } else if (const auto* load = std::get_if<desc::PointForce>(&f.kind)) {
      p.shapes.push_back(head("load", f.name, "f", id) + idx("p", track(p, load->point)) + ",\"dir\":[" +
                         num(load->force.x, 9) + "," + num(load->force.y, 9) + "]}");
    }
  }
}

Picture make_picture(const desc::Scene& scene) {
  Picture p;
  add_bodies(p, scene);
  add_constraints(p, scene);
  add_forces(p, scene);
  return p;
}

// ---- active sets: the scene's start, then each event's changes, replayed along the rows ----

struct ActiveSets {
  std::vector<std::vector<bool>> sets;  // constraints, then forces
  std::vector<int> of_row;              // per row of the trajectory
};

ActiveSets replay_events(const desc::Scene& scene, const Picture& p, const std::vector<std::string>& events_per_row,
                         const std::string& csv_path) {
  const std::size_t nc = scene.constraints.size();
  std::vector<bool> now(nc + scene.forces.size());
  for (std::size_t k = 0; k < nc; ++k) now[k] = !scene.constraints[k].inactive;
  for (std::size_t k = 0; k < scene.forces.size(); ++k) now[nc + k] = !scene.forces[k].inactive;
  std::map<std::string, const desc::Event*> by_name;
  for (const desc::Event& e : scene.events) by_name[e.name] = &e;
  auto set = [&](const std::map<std::string, int>& ids, const std::string& name, std::size_t offset, bool on) {
    const auto it = ids.find(name);
    if (it != ids.end()) now[offset + static_cast<std::size_t>(it->second)] = on;
  };
  ActiveSets out;
  out.sets.push_back(now);
  for (std::size_t row = 0; row < events_per_row.size(); ++row) {
    if (!events_per_row[row].empty()) {
      for (const std::string& name : split(events_per_row[row], ';')) {
        const auto it = by_name.find(name);
        if (it == by_name.end()) {
          throw Error(ErrorCode::bad_scene, csv_path + ":" + std::to_string(row + 2) + ": event '" + name +
                                                "' is not one of the scene's events");
        }
        for (const auto& c : it->second->add_constraints) set(p.constraint_id, c, 0, true);
        for (const auto& c : it->second->release_constraints) set(p.constraint_id, c, 0, false);
        for (const auto& f : it->second->add_forces) set(p.force_id, f, nc, true);
        for (const auto& f : it->second->remove_forces) set(p.force_id, f, nc, false);
      }
      if (now != out.sets.back()) out.sets.push_back(now);
    }
    out.of_row.push_back(static_cast<int>(out.sets.size()) - 1);
  }
  return out;
}

// The rows drawn: all of them up to kReportMaxFrames (and at most kMaxNumbers positions in all), else every
// k-th, with the first, the last and every row where events fire.
constexpr std::size_t kMaxNumbers = 2'000'000;

std::vector<std::size_t> kept_rows(std::size_t rows, std::size_t points, const std::vector<std::string>& events) {
  const std::size_t cap = std::max<std::size_t>(2, std::min(kReportMaxFrames, kMaxNumbers / std::max<std::size_t>(1, 2 * points)));
  const std::size_t stride = rows <= cap ? 1 : (rows + cap - 1) / cap;
  std::vector<std::size_t> kept;
  for (std::size_t i = 0; i < rows; ++i) {
    if (i % stride == 0 || i + 1 == rows || !events[i].empty()) kept.push_back(i);
  }
  return kept;
}

struct Columns {
  std::vector<int> q;  // of the coordinates, in the model's order
  int t = -1, max_abs_phi = -1, passes = -1, active_rows = -1, cond_s = -1, energy = -1;
  std::vector<int> lambda;  // lambda_<row> of every row of the scene
};

Columns find_columns(const CsvTable& csv, const scene_model::Model& model, const std::string& csv_path) {
  auto need = [&](const std::string& name) {
    const int c = csv.column(name);
    if (c < 0) {
      throw Error(ErrorCode::bad_scene, csv_path + ": has no column '" + name + "': it is not a trajectory of this scene");
    }
    return c;
  };
  Columns c;
  c.t = need("t");
  for (const std::string& name : model.coordinate_names()) c.q.push_back(need(name));
  for (const std::string& row : model.all_row_names()) c.lambda.push_back(need("lambda_" + row));
  c.max_abs_phi = need("max_abs_phi");
  c.passes = need("passes");
  c.active_rows = need("active_rows");
  c.cond_s = csv.column("cond_s");
  c.energy = csv.column("energy");
  return c;
}

// Where the page draws a point: (x, y) of a planar scene; of a spatial one, its front view (x, z): the page
// has no 3-D view yet (docs/limits.md).
Eigen::Vector2d point_in_view(const scene_model::Model& model, const desc::PointRef& ref, const Eigen::VectorXd& q, double t) {
  if (!model.spatial()) return model.point_position(ref, q, t);
  const Eigen::Vector3d p = model.point_position3(ref, q, t);
  return {p.x(), p.z()};
}

// The frames: t, the points' positions, the active set, per kept row.
std::string frames_json(const CsvTable& csv, const Columns& c, const std::vector<std::size_t>& kept, const Picture& pic,
                        const scene_model::Model& model, const ActiveSets& sets, double* box) {
  std::string t = "[", xy = "[", set = "[";
  Eigen::VectorXd q(model.nq());
  box[0] = box[1] = HUGE_VAL;
  box[2] = box[3] = -HUGE_VAL;
  for (std::size_t k = 0; k < kept.size(); ++k) {
    const std::vector<double>& row = csv.numbers[kept[k]];
    for (int j = 0; j < model.nq(); ++j) q[j] = row[static_cast<std::size_t>(c.q[static_cast<std::size_t>(j)])];
    const char* sep = k ? "," : "";
    t += sep + num(row[static_cast<std::size_t>(c.t)], 12);
    set += sep + std::to_string(sets.of_row[kept[k]]);
    xy += std::string(sep) + "[";
    for (std::size_t i = 0; i < pic.points.size(); ++i) {
      const Eigen::Vector2d p = point_in_view(model, pic.points[i], q, row[static_cast<std::size_t>(c.t)]);
      xy += (i ? "," : "") + num(p.x(), 9) + "," + num(p.y(), 9);
      if (std::isfinite(p.x()) && std::isfinite(p.y())) {
        box[0] = std::min(box[0], p.x());
        box[1] = std::min(box[1], p.y());
        box[2] = std::max(box[2], p.x());
        box[3] = std::max(box[3], p.y());
      }
    }
    xy += "]";
  }
  return "{\"t\":" + t + "],\"xy\":" + xy + "],\"set\":" + set + "]}";
}

std::string column_series(const CsvTable& csv, int column, const std::vector<std::size_t>& kept, double offset = 0.0) {
  std::string out = "[";
  for (std::size_t k = 0; k < kept.size(); ++k) {
    out += (k ? "," : "") + num(csv.numbers[kept[k]][static_cast<std::size_t>(column)] - offset);
  }
  return out + "]";
}

std::string series_json(const CsvTable& csv, const Columns& c, const std::vector<std::size_t>& kept,
                        const scene_model::Model& model) {
  std::string out = "{\"max_abs_phi\":" + column_series(csv, c.max_abs_phi, kept) +
                    ",\"passes\":" + column_series(csv, c.passes, kept) +
                    ",\"active_rows\":" + column_series(csv, c.active_rows, kept) + ",\"lambda\":{";
  for (std::size_t r = 0; r < c.lambda.size(); ++r) {
    out += (r ? "," : "") + json_quote(model.all_row_names()[r]) + ":" + column_series(csv, c.lambda[r], kept);
  }
  out += "}";
  if (c.energy >= 0 && !kept.empty()) {
    out += ",\"energy_drift\":" + column_series(csv, c.energy, kept, csv.numbers.front()[static_cast<std::size_t>(c.energy)]);
  }
  if (c.cond_s >= 0) out += ",\"cond_s\":" + column_series(csv, c.cond_s, kept);
  // The time between rows, where it varies (events between output times, error-controlled steps).
  double lo = HUGE_VAL, hi = 0.0;
  std::string dt = "[null";
  for (std::size_t k = 1; k < kept.size(); ++k) {
    const double d = csv.numbers[kept[k]][static_cast<std::size_t>(c.t)] - csv.numbers[kept[k - 1]][static_cast<std::size_t>(c.t)];
    lo = std::min(lo, d);
    hi = std::max(hi, d);
    dt += "," + num(d);
  }
  if (kept.size() > 2 && hi - lo > 1e-9 * hi) out += ",\"dt\":" + dt + "]";
  return out + "}";
}

// Per knife edge, its body's angle at each kept row (the blade is drawn along it).
std::string knife_angles(const desc::Scene& scene, const scene_model::Model& model, const Columns& c, const CsvTable& csv,
                         const std::vector<std::size_t>& kept) {
  std::string out = "{";
  for (std::size_t k = 0; k < scene.constraints.size(); ++k) {
    const auto* knife = std::get_if<desc::KnifeEdge>(&scene.constraints[k].kind);
    if (!knife) continue;
    const int angle = model.angle_coordinate(knife->body, scene_model::FieldPath{});
    if (angle < 0) continue;
    out += (out.size() > 1 ? "," : "") + json_quote(scene.constraints[k].name) + ":" +
           column_series(csv, c.q[static_cast<std::size_t>(angle)], kept);
  }
  return out + "}";
}

std::string summary_fields(const Summary& s) {
  auto field = [](const char* key, const std::string& value) { return std::string(",\"") + key + "\":" + value; };
  auto opt = [](const std::optional<double>& x) { return x ? num(*x) : std::string("null"); };
  return "{\"scene\":" + json_quote(s.scene) + field("method", json_quote(s.method)) + field("transport", json_quote(s.transport)) +
         field("status", json_quote(s.status)) + field("h", num(s.h)) + field("end_time", num(s.end_time)) +
         field("eps", num(s.eps)) + field("tol", num(s.tol)) + field("rtol", num(s.rtol)) + field("steps", std::to_string(s.steps)) +
         field("n", std::to_string(s.n)) + field("m", std::to_string(s.m)) + field("passes_mean", num(s.passes_mean)) +
         field("passes_max", std::to_string(s.passes_max)) + field("max_constraint_violation", num(s.max_constraint_violation)) +
         field("max_energy_drift", opt(s.max_energy_drift)) + field("h_min_used", num(s.h_min_used)) +
         field("h_max_used", num(s.h_max_used)) + "}";
}

}  // namespace

int CsvTable::column(std::string_view name) const {
  for (std::size_t i = 0; i < columns.size(); ++i) {
    if (columns[i] == name) return static_cast<int>(i);
  }
  return -1;
}

CsvTable read_csv(const std::string& path, const std::vector<std::string>& text_columns) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::io, path + ": cannot open for reading: " + std::strerror(errno));
  CsvTable table;
  std::string line;
  if (!std::getline(in, line) || in.eof()) throw Error(ErrorCode::bad_scene, path + ":1: no header line");
  table.columns = split(line, ',');
  std::vector<int> text_at;
  for (const std::string& name : text_columns) text_at.push_back(table.column(name));
  std::size_t line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    if (in.eof()) break;  // a last line without its newline is not a whole row
    const std::vector<std::string> cells = split(line, ',');
    if (cells.size() != table.columns.size()) {
      throw Error(ErrorCode::bad_scene, path + ":" + std::to_string(line_number) + ": " + std::to_string(cells.size()) +
                                            " cells, expected " + std::to_string(table.columns.size()) + " (the header's)");
    }
    std::vector<double> numbers(cells.size());
    for (std::size_t i = 0; i < cells.size(); ++i) {
      char* end = nullptr;
      const double x = std::strtod(cells[i].c_str(), &end);
      numbers[i] = (!cells[i].empty() && end && *end == '\0') ? x : std::nan("");
    }
    std::vector<std::string> text;
    for (int c : text_at) text.push_back(c >= 0 ? cells[static_cast<std::size_t>(c)] : std::string());
    table.numbers.push_back(std::move(numbers));
    table.text.push_back(std::move(text));
  }
  return table;
}

std::string run_report_json(const scene_model::LoadedScene& scene, const Summary& s, const CsvTable& trajectory,
                            const std::string& csv_path) {
  const scene_model::SceneDescription description = scene.description();
  const scene_model::Model model(description);
  const Picture pic = make_picture(description);
  const Columns columns = find_columns(trajectory, model, csv_path);
  std::vector<std::string> events;
  for (const auto& text : trajectory.text) events.push_back(text.empty() ? std::string() : text[0]);
  const ActiveSets sets = replay_events(description, pic, events, csv_path);
  const std::vector<std::size_t> kept = kept_rows(trajectory.numbers.size(), pic.points.size(), events);
  double box[4];
  const std::string frames = frames_json(trajectory, columns, kept, pic, model, sets, box);
  std::string event_list = "[";
  for (std::size_t k = 0; k < kept.size(); ++k) {
    if (events[kept[k]].empty()) continue;
    event_list += (event_list.size() > 1 ? "," : "") + std::string("{\"frame\":") + std::to_string(k) +
                  ",\"names\":" + json_quote(events[kept[k]]) + "}";
  }
  std::vector<std::string> constraint_names, force_names;
  for (const auto& c : description.constraints) constraint_names.push_back(c.name);
  for (const auto& f : description.forces) force_names.push_back(f.name);
  auto quoted = [](const std::string& x) { return json_quote(x); };
  auto bits = [](const std::vector<bool>& v) { return json_array(v, [](bool b) { return std::string(b ? "1" : "0"); }); };
  std::string json = "{\"kind\":\"run\",\"summary\":" + summary_fields(s);
  json += ",\"rows_total\":" + std::to_string(trajectory.numbers.size()) + ",\"rows_kept\":" + std::to_string(kept.size());
  json += ",\"points\":" + json_array(pic.labels, quoted);
  json += ",\"shapes\":" + json_array(pic.shapes, [](const std::string& shape) { return shape; });
  json += ",\"constraints\":" + json_array(constraint_names, quoted) + ",\"forces\":" + json_array(force_names, quoted);
  json += ",\"sets\":" + json_array(sets.sets, bits);
  json += ",\"box\":[" + num(box[0], 9) + "," + num(box[1], 9) + "," + num(box[2], 9) + "," + num(box[3], 9) + "]";
  json += ",\"frames\":" + frames + ",\"events\":" + event_list + "]";
  json += ",\"angles\":" + knife_angles(description, model, columns, trajectory, kept);
  json += ",\"series\":" + series_json(trajectory, columns, kept, model) + "}";
  return json;
}

std::string summary_in_words(const scene_model::LoadedScene& scene, const Summary& s) {
  std::string text = "<p><b>" + html_escape(s.scene) + "</b>";
  if (!scene.scene.description().empty()) text += " (" + html_escape(scene.scene.description()) + ")";
  text += ": n = " + std::to_string(s.n) + " coordinates, m = " + std::to_string(s.m) + " constraint rows at the start.</p>";
  if (!s.subsystems.empty()) {
    std::string names;
    for (std::size_t i = 0; i < s.subsystems.size(); ++i) {
      names += (i ? ", " : "") + html_escape(s.subsystems[i]) +
               (i < s.subsystem_pids.size() ? " (pid " + std::to_string(s.subsystem_pids[i]) + ")" : "");
    }
    text += "<p>In " + std::to_string(s.subsystems.size()) + " subsystems, each integrated by a dynamics module of its "
            "own: " + names + "; the constraint module holds every row.</p>";
  }
  text += "<p>Method <b>" + html_escape(s.method) + "</b>, " + html_escape(s.iteration) + " iteration, transport " +
          html_escape(s.transport) + (s.pass_link ? " (pass link)" : "") + "; ";
  if (s.rtol > 0) {
    text += "error-controlled steps, rtol = " + words(s.rtol) + ", atol = " + words(s.atol) + ", h from " + words(s.h_min_used) +
            " to " + words(s.h_max_used) + " s (" + std::to_string(s.rejected_steps) + " steps rejected)";
  } else {
    text += "h = " + words(s.h) + " s";
  }
  text += " to T = " + words(s.end_time) + " s; eps = " + words(s.eps) + ", tol = " + words(s.tol) + ", at most " +
          std::to_string(s.max_passes) + " passes per step, predictor " + std::to_string(s.predictor) + ".</p>";
  text += "<p>" + std::to_string(s.steps) + " steps; max |Phi| = " + words(s.max_constraint_violation) + "; passes per step " +
          words(s.passes_mean) + " on average (max " + std::to_string(s.passes_max) + "); " +
          std::to_string(s.nonconverged_steps) + " steps did not converge";
  if (s.max_energy_drift) text += "; max energy drift " + words(*s.max_energy_drift) + " J";
  if (s.max_cond_s > 0) text += "; max cond(S) " + words(s.max_cond_s);
  if (s.trajectory_error_max) text += "; max q error against the reference " + words(*s.trajectory_error_max);
  text += "; stepping took " + words(s.wall_time_s) + " s, " + std::to_string(s.messages) + " messages.</p>";
  const bool ok = s.status == "ok";
  text += std::string("<p class=\"status ") + (ok ? "ok" : "warn") + "\" id=\"status\">Status: " + html_escape(s.status) + "</p>";
  return text;
}

std::string write_run_report(const std::string& out_dir, const scene_model::LoadedScene& scene, const Summary& s) {
  const std::string csv_path = out_dir + "/trajectory.csv";
  const CsvTable trajectory = read_csv(csv_path, {"events"});
  if (trajectory.numbers.empty()) throw Error(ErrorCode::bad_scene, csv_path + ": no rows to show");
  const std::string data = run_report_json(scene, s, trajectory, csv_path);
  const std::string header = "<h1>" + html_escape(s.scene) + " &middot; " + html_escape(s.method) + "</h1>" +
                             summary_in_words(scene, s);
  const std::string path = out_dir + "/report.html";
  write_file(path, report_page("Stagger: " + s.scene + " - " + s.method, header, data, false));
  return path;
}

std::string report_after_run(bool enabled, const scene_model::LoadedScene& scene, const Summary& s) {
  if (s.out_dir.empty()) return {};
  const std::string path = s.out_dir + "/report.html";
  std::error_code ec;
  if (!enabled) {
    std::filesystem::remove(path, ec);
    return {};
  }
  if (!std::filesystem::exists(s.out_dir + "/trajectory.csv", ec)) return {};
  try {
    const OutputLock lock(s.out_dir, s.scene, /*resume=*/true);  // the folder stays this run's while the report is written
    return write_run_report(s.out_dir, scene, s);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "coordinator: warning: no report.html: %s (trajectory.csv and summary.json stand)\n", e.what());
    return {};
  }
}

std::string write_sweep_report(const std::string& out_dir) {
  const std::string csv_path = out_dir + "/sweep.csv";
  CsvTable csv = read_csv(csv_path, {});
  // Every cell as text: the page picks the columns it plots and shows the rest on hover.
  std::ifstream in(csv_path, std::ios::binary);
  std::string line;
  std::getline(in, line);
  std::string rows = "[";
  std::size_t count = 0;
  while (std::getline(in, line) && !in.eof()) {
    rows += (count++ ? "," : "") + json_array(split(line, ','), [](const std::string& cell) { return json_quote(cell); });
  }
  rows += "]";
  auto quoted = [](const std::string& x) { return json_quote(x); };
  const std::string data = "{\"kind\":\"sweep\",\"columns\":" + json_array(csv.columns, quoted) + ",\"rows\":" + rows + "}";
  const std::string header = "<h1>Stagger sweep</h1><p>" + std::to_string(count) +
                             " runs (sweep.csv). Work-precision diagrams: one point per configuration (the median wall time "
                             "of its repeats); hover a point to see its settings and results. The PNG diagrams beside this "
                             "file (wp_error_*.png, wp_phi_*.png, passes_*.png) show the same data.</p>";
  const std::string path = out_dir + "/report.html";
  write_file(path, report_page("Stagger sweep", header, data, true));
  return path;
}

namespace {

// A script's text inside <script>: "</script" cannot end it early.
std::string script(std::string_view js) {
  std::string out(js);
  std::string lower(out);
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  // Only inside a string, a regular expression or a comment can "</script" stand, where "<\/script" means the same.
  for (std::size_t at = lower.rfind("</script"); at != std::string::npos; at = at ? lower.rfind("</script", at - 1) : std::string::npos) {
    out.replace(at, 2, "<\\/");
  }
  return "<script>\n" + out + "\n</script>\n";
}

}  // namespace

bool report_has_uplot() { return !report_asset("uPlot.iife.min.js").empty(); }

std::string_view report_libs_note() { return report_asset("libs-note.txt"); }

std::string report_page(const std::string& title, const std::string& header_html, const std::string& data_json, bool sweep) {
  std::string page = "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" + html_escape(title) +
                     "</title>\n<style>\n";
  page += report_asset("report.css");
  if (report_has_uplot()) page += report_asset("uPlot.min.css");
  page += "\n</style>\n</head>\n<body>\n";
  // First: every JavaScript error of the page is written into #js-errors (the browser test reads it).
  page += "<pre id=\"js-errors\" hidden></pre>\n";
  page += script(report_asset("errors.js"));
  page += "<header>" + header_html + "</header>\n<main id=\"app\"></main>\n";
  page += "<footer>Made by Stagger's " + std::string(sweep ? "sweep" : "coordinator") + "; plots: " +
          (report_has_uplot() ? "uPlot (npm, inlined)" : "the page's own SVG") + ". One file, no network. The build's libraries: " +
          html_escape(report_libs_note()) + "</footer>\n";
  page += "<pre id=\"drawn\" hidden></pre>\n";
  if (report_has_uplot()) page += script(report_asset("uPlot.iife.min.js"));
  page += "<script>\nconst STAGGER_DATA = " + data_json + ";\n</script>\n";
  page += script(report_asset("plot.js"));
  page += script(report_asset(sweep ? "sweep_report.js" : "run_report.js"));
  page += "</body>\n</html>\n";
  return page;
}

std::string html_escape(std::string_view text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string json_quote(std::string_view text) {
  std::string out = "\"";
  for (char c : text) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (u < 0x20 || c == '<' || c == '>' || c == '&') {  // "</script>" can never close the data's <script>
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", u);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

}  // namespace stagger::coordinator
