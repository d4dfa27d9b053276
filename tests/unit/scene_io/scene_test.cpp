// Unit tests of reading scenes (scene_io/src/scene.cpp) and of the semantic checks the model
// makes while building (model.cpp, constraints.cpp, forces.cpp, layout.cpp). References: the
// scene files' headers (n, m), the digest's documented contents (scene.hpp), and the field paths,
// messages and positions written into the bad scenes below.
#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/model.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

// "line:col" (1-based) of the first occurrence of `marker` in `text`, as the text-format parser
// counts them; the marker must occur exactly once.
std::string line_col_of(const std::string& text, const std::string& marker) {
  const std::size_t at = text.find(marker);
  EXPECT_NE(at, std::string::npos) << "marker '" << marker << "' not in the text";
  EXPECT_EQ(text.find(marker, at + 1), std::string::npos) << "marker '" << marker << "' is not unique";
  int line = 1;
  std::size_t line_start = 0;
  for (std::size_t i = 0; i < at; ++i) {
    if (text[i] == '\n') {
      ++line;
      line_start = i + 1;
    }
  }
  return std::to_string(line) + ":" + std::to_string(at - line_start + 1);
}

std::string to_json(const scene::Scene& scene) {
  std::string json;
  const auto status = google::protobuf::util::MessageToJsonString(scene, &json);
  EXPECT_TRUE(status.ok()) << status.ToString();
  return json;
}

// ---------------------------------------------------------------------------------------------
// The shipped scenes.

TEST(ShippedScenes, LoadWithTheSizesTheirHeadersState) {
  // Reference: the headers of scenes/*.pbtxt: pendulum q = (x, y), 1 row; crank q = (theta, phi,
  // x, y), 3 rows (pin x, pin y, slider); knife edge q = (x, y, theta), 1 nonholonomic row.
  struct Case {
    const char* file;
    int n, m;
    bool nonholonomic;
  };
  for (const Case& c : {Case{"scenes/pendulum.pbtxt", 2, 1, false}, Case{"scenes/slider_crank.pbtxt", 4, 3, false},
                        Case{"scenes/knife_edge.pbtxt", 3, 1, true}, Case{"scenes/axle_moving_track.pbtxt", 9, 7, false}}) {
    const LoadedScene loaded = load_scene_file(test::source_path(c.file));
    EXPECT_EQ(loaded.source, test::source_path(c.file));
    const Model model(loaded.description());
    EXPECT_EQ(model.n(), c.n) << c.file;
    EXPECT_EQ(model.m(), c.m) << c.file;
    EXPECT_EQ(model.has_nonholonomic(), c.nonholonomic) << c.file;
  }
}

TEST(ShippedScenes, CoordinateNamesComeFromTheScene) {
  // Reference: coordinate_names and velocity_names of scenes/slider_crank.pbtxt.
  const Model model(load_scene_file(test::source_path("scenes/slider_crank.pbtxt")).description());
  EXPECT_EQ(model.coordinate_names(), (std::vector<std::string>{"theta", "phi", "x", "y"}));
  EXPECT_EQ(model.velocity_names(), (std::vector<std::string>{"dtheta", "dphi", "dx", "dy"}));
  EXPECT_EQ(model.row_names(), (std::vector<std::string>{"crank_pin.1", "crank_pin.2", "slider"}));
}

TEST(ShippedScenes, MissingFileIsABadScene) {
  // Reference: scene.hpp: load_scene_file throws stagger::Error(bad_scene) naming the path.
  try {
    (void)load_scene_file(test::source_path("scenes/no_such_scene.pbtxt"));
    ADD_FAILURE() << "a missing file loaded";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::bad_scene);
    EXPECT_TRUE(contains(e.what(), "no_such_scene.pbtxt")) << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// Digest.

TEST(SceneDigest, EmbeddedCrankEqualsTheFile) {
  // Reference: scene_io/CMakeLists.txt compiles scenes/slider_crank.pbtxt into the binary.
  const LoadedScene file = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const LoadedScene embedded = embedded_slider_crank();
  EXPECT_EQ(embedded.source, "<embedded slider_crank>");
  EXPECT_EQ(scene_digest(embedded.scene), scene_digest(file.scene));
}

TEST(SceneDigest, IgnoresSolverSettingsButNotTheModel) {
  // Reference: scene.hpp: the digest covers bodies, constraints, forces, not the solver block.
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const std::uint64_t base = scene_digest(loaded.scene);

  scene::Scene solver_changed = loaded.scene;
  solver_changed.mutable_solver()->set_eps(1e-3);
  solver_changed.mutable_solver()->set_step(0.002);
  solver_changed.mutable_solver()->set_constraint_solver("staggered-position");
  solver_changed.mutable_solver()->set_max_passes(1);
  EXPECT_EQ(scene_digest(solver_changed), base);
  scene::Scene solver_cleared = loaded.scene;
  solver_cleared.clear_solver();
  EXPECT_EQ(scene_digest(solver_cleared), base);

  scene::Scene mass_changed = loaded.scene;
  ASSERT_TRUE(mass_changed.bodies(1).has_planar());
  mass_changed.mutable_bodies(1)->mutable_planar()->set_mass(1.0000001);  // rod, 1 kg in the file
  EXPECT_NE(scene_digest(mass_changed), base);
  scene::Scene length_changed = loaded.scene;
  length_changed.mutable_bodies(0)->mutable_points(0)->mutable_local()->set_x(0.1000001);  // crank r
  EXPECT_NE(scene_digest(length_changed), base);
}

TEST(SceneDigest, SurvivesJsonRoundTrip) {
  // Reference: protobuf's JSON mapping prints doubles in round-trip precision, so the parsed-back
  // scene serialises to the same bytes and digest.
  for (const char* file : {"scenes/pendulum.pbtxt", "scenes/slider_crank.pbtxt", "scenes/knife_edge.pbtxt",
                           "scenes/axle_moving_track.pbtxt"}) {  // the last with at_t, line_body and an expression
    const LoadedScene loaded = load_scene_file(test::source_path(file));
    const std::string json = to_json(loaded.scene);
    const LoadedScene back = parse_scene(json, "x.json", "json");
    EXPECT_EQ(scene_digest(back.scene), scene_digest(loaded.scene)) << file << "\n" << json;
    EXPECT_EQ(back.source, "x.json");
  }
}

TEST(SceneDigest, JsonFileLoadsByExtension) {
  // Reference: load_scene_file picks the JSON mapping for a .json name (scene.hpp).
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const std::string path = test::fresh_dir("scene_json") + "/crank.json";
  {
    std::ofstream out(path);
    out << to_json(loaded.scene);
  }
  const LoadedScene back = load_scene_file(path);
  EXPECT_EQ(scene_digest(back.scene), scene_digest(loaded.scene));
  // JSON keeps no positions: where() falls back to the source name.
  EXPECT_EQ(back.where(FieldPath{}.child("bodies", 0).child("name")), path);
}

TEST(SceneDigest, SurvivesTextRoundTrip) {
  // Reference: to_text prints text format; parsing it back gives the same model.
  const LoadedScene loaded = load_scene_file(test::source_path("scenes/knife_edge.pbtxt"));
  const LoadedScene back = parse_scene(to_text(loaded.scene), "printed.pbtxt");
  EXPECT_EQ(scene_digest(back.scene), scene_digest(loaded.scene)) << to_text(loaded.scene);
}

// ---------------------------------------------------------------------------------------------
// Syntax errors name the source and the line.

TEST(SceneSyntax, ErrorNamesFileAndLine) {
  // Reference: each text has its only error on line 3; the message must start "<source>:3:".
  const char* const texts[] = {
      // an unknown field in a body
      "name: \"bad\"\nbodies {\n  name: \"p\" particle { mass: 1.0 } weight: 2\n}\n",
      // a missing value
      "name: \"bad\"\nbodies {\n  particle { mass: }\n}\n",
      // an unknown enum value
      "name: \"bad\"\nconstraints {\n  distance { form: CUBED }\n}\n",
  };
  for (const char* text : texts) {
    try {
      (void)parse_scene(text, "syntax_test.pbtxt");
      ADD_FAILURE() << "parsed:\n" << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::bad_scene) << e.what();
      EXPECT_TRUE(contains(e.what(), "syntax_test.pbtxt:3:")) << e.what() << "\nfor\n" << text;
    }
  }
}

TEST(SceneSyntax, BadJsonIsABadScene) {
  // Reference: scene.hpp: a JSON parse error is stagger::Error(bad_scene) naming the source.
  try {
    (void)parse_scene("{\"bodies\": [ {\"name\": 3,", "broken.json", "json");
    ADD_FAILURE() << "broken JSON parsed";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::bad_scene);
    EXPECT_TRUE(contains(e.what(), "broken.json")) << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// Semantic errors: Model(...) throws SceneError naming the field path and what is wrong.

struct BadScene {
  std::string name;
  std::string text;
  std::string path;                   // expected SceneError::path().str()
  std::vector<std::string> contains;  // substrings of what()
  std::string marker;                 // if not empty: where(path) must point at this text
};

void PrintTo(const BadScene& c, std::ostream* os) { *os << c.name; }

const std::string kParticle = "bodies { name: \"p\" particle { mass: 1 } }\n";

std::vector<BadScene> bad_scenes() {
  return {
      {"UnknownBodyInRevolute",
       kParticle + "constraints {\n  name: \"pin\"\n  revolute {\n    a { body: \"ghost\" }\n    b { body: \"p\" }\n  }\n}\n",
       "constraints[0].revolute.a.body",
       {"constraints[0].revolute.a.body", "unknown body 'ghost'"},
       "body: \"ghost\""},
      {"UnknownPoint",
       "bodies { name: \"b\" planar { mass: 1 inertia: 0.1 } points { name: \"tip\" local { x: 0.1 } } }\n"
       "constraints { name: \"pin\" revolute {\n  a { body: \"b\" point: \"nowhere\" }\n  b { at { x: 0 } } } }\n",
       "constraints[0].revolute.a.point",
       {"body 'b' has no point 'nowhere'"},
       "point: \"nowhere\""},
      {"ZeroMass", "name: \"m\"\nbodies {\n  name: \"p\"\n  particle {\n    mass: 0\n  }\n}\n", "bodies[0].particle.mass",
       {"bodies[0].particle.mass", "must be > 0"}, "mass: 0"},
      {"NegativeInertia", "bodies {\n  name: \"b\"\n  planar { mass: 1 inertia: -0.1 }\n}\n", "bodies[0].planar.inertia",
       {"must be > 0", "-0.1"}, "inertia: -0.1"},
      {"ZeroLengthDistance",
       kParticle + "constraints { name: \"rod\" distance { a { body: \"p\" } b { at { x: 1 } } length: 0 } }\n",
       "constraints[0].distance.length", {"length must be > 0"}, "length: 0"},
      {"ParticleWithNonZeroLocalPoint",
       "bodies {\n  name: \"p\"\n  particle { mass: 1 }\n  points { name: \"off\" local { x: 0.1 } }\n}\n",
       "bodies[0].points[0].local", {"a particle has no extent"}, "local { x: 0.1 }"},
      {"AngleLockOnParticle",
       kParticle + "bodies { name: \"r\" rotor { inertia: 0.1 } }\n"
                   "constraints { name: \"lock\" angle_lock { body_a: \"r\" body_b: \"p\" } }\n",
       "constraints[0].angle_lock.body_b", {"'p' is a particle and has no angle"}, "body_b: \"p\""},
      {"DuplicateBodyName", kParticle + kParticle, "bodies[1].name", {"duplicate body name 'p'"}, ""},
      // Issue 12 item 5: every name is a column of trajectory.csv, so it must be a plain CSV field and unique.
      {"CommaInCoordinateName", "bodies {\n  name: \"p\"\n  particle { mass: 1 }\n  coordinate_names: [\"x,1\", \"y\"]\n}\n",
       "bodies[0].coordinate_names[0]", {"'x,1' cannot be a column of trajectory.csv", "no commas, quotes or control"},
       "coordinate_names"},
      {"NewlineInConstraintName",
       kParticle + "constraints { name: \"rod\\nx\" distance { a { body: \"p\" } b { at { x: 1 } } length: 1 } }\n",
       "constraints[0].name", {"cannot be a column of trajectory.csv"}, ""},
      {"QuoteInBodyName", "bodies { name: \"a\\\"b\" particle { mass: 1 } }\n", "bodies[0].name",
       {"cannot be a column of trajectory.csv"}, ""},
      {"DuplicateColumn",
       "bodies { name: \"p\" particle { mass: 1 } coordinate_names: [\"x\", \"y\"] }\n"
       "bodies { name: \"r\" particle { mass: 1 } coordinate_names: [\"u\", \"x\"] }\n",
       "bodies[1].coordinate_names[1]", {"'x' is a second column of trajectory.csv", "the name of coordinate 0"}, ""},
      {"ReservedColumn", "bodies { name: \"p\" particle { mass: 1 } coordinate_names: [\"t\", \"y\"] }\n",
       "bodies[0].coordinate_names[0]", {"'t' is a second column of trajectory.csv", "a column trajectory.csv writes itself"}, ""},
      {"VelocityClashesWithLambdaColumn",
       "bodies { name: \"p\" particle { mass: 1 } velocity_names: [\"lambda_rod\", \"vy\"] }\n"
       "constraints { name: \"rod\" distance { a { body: \"p\" } b { at { x: 1 } } length: 1 } }\n",
       "constraints[0].name", {"'lambda_rod' is a second column of trajectory.csv", "the name of velocity 0"}, ""},
      {"DuplicateConstraintName",
       kParticle + "constraints { name: \"c\" distance { a { body: \"p\" } b { at { x: 1 } } length: 1 } }\n"
                   "constraints { name: \"c\" distance { a { body: \"p\" } b { at { y: 1 } } length: 1 } }\n",
       "constraints[1].name", {"duplicate constraint name 'c'"}, ""},
      {"ConstraintWithNoKind", kParticle + "\nconstraints { name: \"empty\" }\n", "constraints[0]",
       {"constraint 'empty' has no kind"}, "constraints { name"},
      {"KnifeEdgeOnParticle", kParticle + "constraints { name: \"k\" knife_edge { body: \"p\" } }\n",
       "constraints[0].knife_edge.body", {"a knife edge needs a planar body"}, "body: \"p\" } }"},
      {"InitialPositionWrongCount", "bodies { name: \"p\" particle { mass: 1 } initial_position: [0, 0, 0] }\n",
       "bodies[0].initial_position", {"has 2 coordinates, got 3 entries"}, ""},
      {"RotorNegativeMass", "bodies { name: \"r\" rotor { inertia: 0.1 mass: -1 } }\n", "bodies[0].rotor.mass",
       {"value >= 0 (kg)"}, ""},
      {"RotorZeroInertia", "bodies { name: \"r\" rotor { inertia: 0 } }\n", "bodies[0].rotor.inertia", {"must be > 0"},
       ""},
      {"GroundIsReserved", "bodies { name: \"ground\" particle { mass: 1 } }\n", "bodies[0].name",
       {"'ground' is reserved"}, ""},
      {"BodyWithNoKind", "bodies { name: \"p\" }\n", "bodies[0]", {"body 'p' has no kind"}, ""},
      {"NoBodies", "name: \"empty\"\n", "bodies", {"no bodies"}, ""},
      {"DuplicatePoint",
       "bodies { name: \"b\" planar { mass: 1 inertia: 1 } points { name: \"q\" } points { name: \"q\" } }\n",
       "bodies[0].points[1].name", {"duplicate point 'q'"}, ""},
      {"ZeroLineDirection",
       "bodies { name: \"b\" planar { mass: 1 inertia: 1 } }\n"
       "constraints { name: \"s\" point_on_line { point { body: \"b\" } direction { x: 0 y: 0 } } }\n",
       "constraints[0].point_on_line.direction", {"non-zero"}, ""},
      {"AtOnABodyPoint", kParticle + "constraints { name: \"pin\" revolute { a { body: \"p\" at { x: 1 } } b { } } }\n",
       "constraints[0].revolute.a.at", {"'at' is for ground points"}, ""},
      {"BothPointsOnGround",
       kParticle + "constraints { name: \"rod\" distance { a { at { x: 1 } } b { at { y: 1 } } length: 1 } }\n",
       "constraints[0].distance", {"both points are on the ground"}, ""},
      {"UnknownBodyInForce",
       kParticle + "forces { name: \"f\" point_force { point { body: \"ghost\" } force { x: 1 } } }\n",
       "forces[0].point_force.point.body", {"unknown body 'ghost'"}, ""},
      {"TorqueOnGround", kParticle + "forces { name: \"t\" torque { body: \"ground\" torque: 1 } }\n",
       "forces[0].torque.body", {"must act on a body"}, ""},
      {"NegativeStiffness",
       kParticle + "forces { name: \"s\" spring { a { body: \"p\" } b { at { x: 1 } } stiffness: -1 } }\n",
       "forces[0].spring.stiffness", {"must be a finite value >= 0"}, ""},
      {"ForceWithNoKind", kParticle + "forces { name: \"nothing\" }\n", "forces[0]", {"force 'nothing' has no kind"}, ""},
      // Issue 13: expressions, moving ground points, lines in bodies.
      {"UnknownFunctionInDrivenAngle",
       "bodies { name: \"r\" rotor { inertia: 0.1 } }\nconstraints {\n  name: \"d\"\n  driven_angle {\n    body_b: \"r\"\n"
       "    expression: \"0.1 * sni(t)\"\n  }\n}\n",
       "constraints[0].driven_angle.expression",
       {"constraints[0].driven_angle.expression: column 7: unknown function 'sni'"},
       "expression: "},
      {"ExpressionAndSinusoidBoth",
       "bodies { name: \"r\" rotor { inertia: 0.1 } }\n"
       "constraints { name: \"d\" driven_angle { body_b: \"r\" expression: \"t\" amplitude: 1 } }\n",
       "constraints[0].driven_angle.expression", {"either 'expression' or poly/amplitude/omega/phase, not both"}, ""},
      {"BadPathExpression",
       kParticle + "constraints { name: \"pin\" revolute {\n  a { body: \"p\" }\n  b { at_t { x: \"t\" y: \"sin(t\" } } } }\n",
       "constraints[0].revolute.b.at_t.y", {"column 6: expected ',' or ')'"}, "y: \"sin(t\""},
      {"AtAndAtTBoth",
       kParticle + "constraints { name: \"pin\" revolute { a { body: \"p\" } b { at { x: 1 } at_t { x: \"t\" } } } }\n",
       "constraints[0].revolute.b.at_t", {"not both"}, ""},
      {"AtTOnABodyPoint", kParticle + "forces { name: \"s\" spring { a { body: \"p\" at_t { x: \"t\" } } b { } } }\n",
       "forces[0].spring.a.at_t", {"'at_t' is for ground points"}, ""},
      {"UnknownLineBody",
       kParticle + "constraints { name: \"l\" point_on_line { point { body: \"p\" } line_body: \"ghost\" direction { x: 1 } } }\n",
       "constraints[0].point_on_line.line_body", {"unknown body 'ghost'"}, "line_body"},
      {"LineInAParticle",
       kParticle + "bodies { name: \"q\" particle { mass: 1 } }\n"
                   "constraints { name: \"l\" point_on_line { point { body: \"p\" } line_body: \"q\" direction { x: 1 } } }\n",
       "constraints[0].point_on_line.line_body", {"is a particle"}, ""},
      {"PointOnItsOwnLine",
       "bodies { name: \"b\" planar { mass: 1 inertia: 1 } }\n"
       "constraints { name: \"l\" point_on_line { point { body: \"b\" } line_body: \"b\" direction { x: 1 } } }\n",
       "constraints[0].point_on_line.point", {"the line's own body"}, ""},
      {"GroundPointOnGroundLine",
       kParticle + "constraints { name: \"l\" point_on_line { point { at_t { x: \"t\" } } direction { x: 1 } } }\n",
       "constraints[0].point_on_line.point", {"the point must be on a body"}, ""},
  };
}

class BadScenes : public ::testing::TestWithParam<BadScene> {};

TEST_P(BadScenes, ModelThrowsSceneErrorNamingTheField) {
  // Reference: the table entry: the field path written into the bad text, and the words of the
  // check that must reject it (model.cpp, constraints.cpp, forces.cpp, layout.cpp).
  const BadScene& c = GetParam();
  const LoadedScene loaded = parse_scene(c.text, "src");
  try {
    const Model model(loaded.description());
    ADD_FAILURE() << "built a model with n = " << model.n() << " from\n" << c.text;
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path().str(), c.path) << e.what();
    // The message starts with the path, then says what is wrong.
    EXPECT_TRUE(contains(e.what(), c.path + ": ")) << e.what();
    for (const std::string& s : c.contains) EXPECT_TRUE(contains(e.what(), s)) << "'" << s << "' not in: " << e.what();
    EXPECT_TRUE(contains(e.what(), e.detail())) << e.what();
    if (!c.marker.empty()) {
      // Reference: the marker's position in the text, counted here (1-based line and column).
      EXPECT_EQ(loaded.where(e.path()), "src:" + line_col_of(c.text, c.marker)) << "path " << e.path().str();
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Table, BadScenes, ::testing::ValuesIn(bad_scenes()),
                         [](const ::testing::TestParamInfo<BadScene>& param) { return param.param.name; });

TEST(BadScenesTable, HasAtLeastTwelveEntriesAndTwoPositions) {
  // The brief asks for at least 12 bad scenes and at least two where() checks.
  const auto table = bad_scenes();
  int positions = 0;
  for (const auto& c : table) positions += c.marker.empty() ? 0 : 1;
  EXPECT_GE(table.size(), 12u);
  EXPECT_GE(positions, 2);
}

TEST(SceneErrorLocation, WhereGivesLineOfTheOffendingField) {
  // Reference: the unknown body's field `body` is written on line 5, column 18 of this text; the
  // zero mass of the second body on line 5, column 5 of the second text (counted by hand).
  const std::string text =
      "name: \"loc\"\n"                              // 1
      "bodies { name: \"p\" particle { mass: 1 } }\n"  // 2
      "constraints {\n"                              // 3
      "  name: \"pin\"\n"                            // 4
      "  revolute { a { body: \"ghost\" } b { body: \"p\" } }\n"  // 5
      "}\n";                                         // 6
  const LoadedScene loaded = parse_scene(text, "src");
  try {
    const Model model(loaded.description());
    ADD_FAILURE() << "built a model";
  } catch (const SceneError& e) {
    EXPECT_EQ(loaded.where(e.path()), "src:5:18") << e.what();
  }
  const std::string text2 =
      "bodies { name: \"p\" particle { mass: 1 } }\n"  // 1
      "bodies {\n"                                   // 2
      "  name: \"q\"\n"                              // 3
      "  particle {\n"                               // 4
      "    mass: 0\n"                                // 5
      "  }\n"                                        // 6
      "}\n";
  const LoadedScene loaded2 = parse_scene(text2, "src");
  try {
    const Model model(loaded2.description());
    ADD_FAILURE() << "built a model";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path().str(), "bodies[1].particle.mass");
    EXPECT_EQ(loaded2.where(e.path()), "src:5:5") << e.what();
  }
}

}  // namespace
}  // namespace stagger::scene_model
