// The scene's `assemble` (docs/method.md 2.1): consistent initial values from a partial specification.
// Reference: the crank scene's own initial state (scenes/slider_crank.pbtxt, consistent to rounding: from
// ../shared/reference/README.md), which assembly from the crank angle and rate alone must reproduce.
#include <string>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/model.hpp"
#include "stagger_core/scene_error.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

const std::string kExactRod = "initial_position: [-0.25268025514207865, 0.1936491673103709, 0.04999999999999999]";
const std::string kExactRodV = "initial_velocity: [-6.523066620425702e-17, -0.4125879952440138, 1.263186419355512e-17]";

std::string crank_text() { return test::slurp(test::source_path("scenes/slider_crank.pbtxt")); }

// The crank scene with the rod's state replaced (a rough guess) and an assemble block.
std::string crank_with(const std::string& rod_q, const std::string& rod_v, const std::string& assemble) {
  std::string text = crank_text();
  const std::size_t q = text.find(kExactRod);
  const std::size_t v = text.find(kExactRodV);
  EXPECT_NE(q, std::string::npos);
  EXPECT_NE(v, std::string::npos);
  text.replace(v, kExactRodV.size(), rod_v);
  text.replace(q, kExactRod.size(), rod_q);
  return text + assemble;
}

Model model_of(const std::string& text) { return Model(parse_scene(text, "inline.pbtxt").description()); }

TEST(Assemble, CrankFromItsAngleAndRateIsThePapersInitialState) {
  const Model exact = model_of(crank_text());
  // Guess: the rod 0.05 rad, 4 cm and 2 cm off, at rest.
  const Model assembled = model_of(crank_with("initial_position: [-0.2, 0.15, 0.03]", "initial_velocity: [0, 0, 0]",
                                              "assemble { keep: [\"theta\"] }"));
  const Eigen::VectorXd q = assembled.initial_q(), v = assembled.initial_v();
  EXPECT_EQ(q[0], exact.initial_q()[0]);  // kept: the same bits
  EXPECT_EQ(v[0], exact.initial_v()[0]);
  EXPECT_LE((q - exact.initial_q()).cwiseAbs().maxCoeff(), 1e-13) << q.transpose();
  EXPECT_LE((v - exact.initial_v()).cwiseAbs().maxCoeff(), 1e-12) << v.transpose();
  EXPECT_LE(assembled.phi(q, v, 0.0).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LE((assembled.B(q, 0.0) * v + assembled.phi_t(q, 0.0)).cwiseAbs().maxCoeff(), 1e-12);
  // Not vacuous: the guess itself is far off the constraints.
  const Model unassembled = model_of(crank_with("initial_position: [-0.2, 0.15, 0.03]", "initial_velocity: [0, 0, 0]", ""));
  EXPECT_GE(unassembled.phi(unassembled.initial_q(), unassembled.initial_v(), 0.0).cwiseAbs().maxCoeff(), 1e-2);
}

TEST(Assemble, KeptCoordinatesAndAConsistentStateStayAsGiven) {
  // Assembling the consistent scene changes nothing beyond rounding; with every coordinate kept, nothing.
  const Model exact = model_of(crank_text());
  const Model again = model_of(crank_text() + "assemble { keep: [\"theta\"] }");
  EXPECT_LE((again.initial_q() - exact.initial_q()).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LE((again.initial_v() - exact.initial_v()).cwiseAbs().maxCoeff(), 1e-15);
  const Model all = model_of(crank_with("initial_position: [-0.2, 0.15, 0.03]", "initial_velocity: [0, 0, 0]",
                                        "assemble { keep: [\"theta\", \"phi\", \"x\", \"y\"] }"));
  EXPECT_EQ(all.initial_q()[1], -0.2);
  EXPECT_EQ(all.initial_q()[2], 0.15);
}

TEST(Assemble, ErrorsNameTheField) {
  try {
    model_of(crank_text() + "assemble { keep: [\"theta\", \"omega\"] }");
    FAIL() << "an unknown coordinate was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path().str(), "assemble.keep[1]");
    EXPECT_NE(std::string(e.what()).find("no coordinate named 'omega'"), std::string::npos) << e.what();
  }
  try {
    // Only phi is free: three rows cannot be met by one coordinate from x = 0.15, y = 0.03.
    model_of(crank_with("initial_position: [-0.2, 0.15, 0.03]", "initial_velocity: [0, 0, 0]",
                        "assemble { keep: [\"theta\", \"x\", \"y\"] }"));
    FAIL() << "an impossible assembly was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path().str(), "assemble");
    EXPECT_NE(std::string(e.what()).find("could not be met"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stagger::scene_model
