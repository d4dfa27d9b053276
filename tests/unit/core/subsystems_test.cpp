// stagger_core/subsystems.hpp: the partition of a scene's bodies, a subsystem's own scene (its bodies and
// the forces on them alone) and where its coordinates sit in the whole q; the subsystem's model computes
// the same M^-1 Q as the whole scene's, value for value (what makes a split run bit-identical).
#include "stagger_core/subsystems.hpp"

#include <gtest/gtest.h>

#include "scene_io/scene.hpp"
#include "stagger_core/scene_error.hpp"
#include "test_support.hpp"

namespace stagger::scene_model {
namespace {

SceneDescription crank() {
  return load_scene_file(test::source_path("scenes/slider_crank_subsystems.pbtxt")).description();
}

TEST(SubsystemPartition, PartitionFollowsTheFieldsOrSplitsEvenly) {
  const Partition p = partition(crank(), 0);
  EXPECT_EQ(p.names, (std::vector<std::string>{"crank", "rod"}));
  EXPECT_EQ(p.of_body, (std::vector<int>{0, 1}));
  EXPECT_TRUE(p.split());
  // --subsystems 1: one module for the whole scene, whatever the fields say.
  EXPECT_FALSE(partition(crank(), 1).split());
  EXPECT_EQ(partition(crank(), 1).names, (std::vector<std::string>{""}));
  // Even groups of consecutive bodies: 10 bodies in 3 groups of 4, 3, 3 (floor(i K / N)).
  const Partition even = partition(chain_scene(10).description(), 3);
  EXPECT_EQ(even.names, (std::vector<std::string>{"1", "2", "3"}));
  EXPECT_EQ(even.of_body, (std::vector<int>{0, 0, 0, 0, 1, 1, 1, 2, 2, 2}));
  EXPECT_FALSE(partition(chain_scene(10).description(), 0).split());
}

TEST(SubsystemPartition, PartitionRefusesNamingTheField) {
  SceneDescription partial = crank();
  partial.bodies[1].subsystem.clear();
  try {
    (void)partition(partial, 0);
    FAIL() << "a body without a subsystem beside one with";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.path().str(), "bodies[1].subsystem");
  }
  EXPECT_THROW((void)partition(crank(), 2), SceneError);                        // the scene names its own
  EXPECT_THROW((void)partition(chain_scene(4).description(), 5), SceneError);  // more groups than bodies
}

TEST(SubsystemPartition, ASubsystemHasItsBodiesAndTheForcesOnThemAlone) {
  const SceneDescription whole = crank();
  const Partition p = partition(whole, 0);
  const SceneDescription rod = subsystem_scene(whole, p, 1);
  ASSERT_EQ(rod.bodies.size(), 1u);
  EXPECT_EQ(rod.bodies[0].name, "rod");
  EXPECT_TRUE(rod.constraints.empty());  // the constraint module's
  ASSERT_EQ(rod.forces.size(), 1u);      // gravity acts in every subsystem
  EXPECT_EQ(rod.forces[0].name, "gravity");
  // A torque on the crank goes to the crank's subsystem only.
  SceneDescription driven = whole;
  desc::Force torque;
  torque.name = "motor";
  torque.kind = desc::Torque{"crank", 0.5, {}, false};
  driven.forces.push_back(torque);
  EXPECT_EQ(subsystem_scene(driven, p, 0).forces.size(), 2u);
  EXPECT_EQ(subsystem_scene(driven, p, 1).forces.size(), 1u);
  // A spring between the two subsystems: in neither subsystem's scene, in the interface scene (every body,
  // that force alone).
  SceneDescription coupled = whole;
  desc::Force spring;
  spring.name = "coupling";
  spring.kind = desc::Spring{desc::PointRef{"crank", "pin", {}, {}}, desc::PointRef{"rod", "crank_end", {}, {}}, 10.0, 0.0, 0.0};
  coupled.forces.push_back(spring);
  EXPECT_EQ(subsystem_scene(coupled, p, 0).forces.size(), 1u);  // gravity
  EXPECT_EQ(subsystem_scene(coupled, p, 1).forces.size(), 1u);
  const SceneDescription between = interface_scene(coupled, p);
  ASSERT_EQ(between.forces.size(), 1u);
  EXPECT_EQ(between.forces[0].name, "coupling");
  EXPECT_EQ(between.bodies.size(), 2u);
  EXPECT_TRUE(between.constraints.empty());
  EXPECT_TRUE(interface_scene(whole, p).forces.empty());
  // Not split: nothing is between subsystems.
  EXPECT_TRUE(interface_scene(coupled, partition(coupled, 1)).forces.empty());
  // Three links in three subsystems: the wall's spring (ground to link 1) is the first subsystem's, the springs
  // between the links are the interface's; the events are the coordinator's to decide (no subsystem has any).
  const SceneDescription three = load_scene_file(test::source_path("scenes/three_link_deploy_a.pbtxt")).description();
  const Partition links = partition(three, 3);
  const auto names = [](const std::vector<desc::Force>& forces) {
    std::vector<std::string> out;
    for (const desc::Force& f : forces) out.push_back(f.name);
    return out;
  };
  EXPECT_EQ(names(subsystem_scene(three, links, 0).forces), (std::vector<std::string>{"spring_wall"}));
  EXPECT_EQ(names(subsystem_scene(three, links, 2).forces), (std::vector<std::string>{"deploy"}));
  EXPECT_EQ(names(interface_scene(three, links).forces), (std::vector<std::string>{"spring_12", "spring_23"}));
  EXPECT_TRUE(subsystem_scene(three, links, 1).events.empty());
}

// Each subsystem's model computes its bodies' M^-1 Q exactly as the whole scene's does (a planar chain and a
// spatial one, with gyroscopic terms), and the index puts every coordinate and velocity back in its place once.
TEST(SubsystemPartition, TheSubsystemsModelsAreTheWholesBodyForBodyBitForBit) {
  for (const LoadedScene& loaded : {chain_scene(9), chain3d_scene(7)}) {
    const SceneDescription whole_scene = loaded.description();
    const Model whole(whole_scene);
    Eigen::VectorXd q = whole.initial_q();
    Eigen::VectorXd v = Eigen::VectorXd::LinSpaced(whole.n(), -1.0, 2.0);
    const Eigen::VectorXd a_whole = whole.inv_mass().cwiseProduct(whole.Q(q, v, 0.3));
    const Partition p = partition(whole_scene, 3);
    std::vector<int> seen_q(static_cast<std::size_t>(whole.nq()), 0), seen_v(static_cast<std::size_t>(whole.n()), 0);
    for (int i = 0; i < 3; ++i) {
      const Model part(subsystem_scene(whole_scene, p, i));
      const SubsystemIndex at = subsystem_index(whole, part);
      ASSERT_EQ(at.q.size(), static_cast<std::size_t>(part.nq()));
      ASSERT_EQ(at.v.size(), static_cast<std::size_t>(part.n()));
      for (int k : at.q) ++seen_q[static_cast<std::size_t>(k)];
      for (int k : at.v) ++seen_v[static_cast<std::size_t>(k)];
      const Eigen::VectorXd a_part = part.inv_mass().cwiseProduct(part.Q(gather(q, at.q), gather(v, at.v), 0.3));
      const Eigen::VectorXd expected = gather(a_whole, at.v);
      for (Eigen::Index k = 0; k < a_part.size(); ++k) EXPECT_EQ(a_part[k], expected[k]) << loaded.scene.name() << " " << k;
      Eigen::VectorXd back = Eigen::VectorXd::Zero(whole.n());
      scatter(a_part, at.v, back);
      EXPECT_EQ(gather(back, at.v), a_part);
    }
    EXPECT_EQ(seen_q, std::vector<int>(static_cast<std::size_t>(whole.nq()), 1));
    EXPECT_EQ(seen_v, std::vector<int>(static_cast<std::size_t>(whole.n()), 1));
  }
}

}  // namespace
}  // namespace stagger::scene_model
