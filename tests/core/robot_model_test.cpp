// The robot model: forward kinematics from the URDF's joint origins and axes, limits from its
// <limit> tags, and errors that name the file and the joint.
#include <gtest/gtest.h>

#include <unistd.h>
#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <random>

#include "vitreo/core/config.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/robot_model.hpp"

namespace vitreo {
namespace {

const std::string kUrdf = std::string(VITREO_SOURCE_DIR) + "/config/robot.urdf";

std::string read(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// Writes text to a fresh temporary URDF and returns its path.
std::string write_temp(const std::string& text, const std::string& tag) {
  const std::string path =
      testing::TempDir() + "robot_" + tag + "_" + std::to_string(getpid()) + ".urdf";
  std::ofstream(path) << text;
  return path;
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

/// The error of loading text as the URDF (from a temporary file, named in `*path` if given),
/// or "" if it loads.
std::string load_error(const std::string& text, std::string* path = nullptr) {
  const std::string file = write_temp(text, "broken");
  if (path != nullptr) *path = file;
  std::string message;
  try {
    RobotModel::load(file);
  } catch (const config::Error& error) {
    message = error.what();
  }
  std::filesystem::remove(file);
  return message;
}

TEST(RobotModel, DefaultUrdfReproducesTheDirectionFormula) {
  const RobotModel robot = RobotModel::load(kUrdf);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> angle(-1.3, 1.3), roll(-3.0, 3.0), depth(0.0, 24.0);
  for (int trial = 0; trial < 1000; ++trial) {
    const JointVector q{angle(rng), angle(rng), roll(rng), depth(rng)};
    const Eigen::Vector3d d = direction(q[kPhi], q[kPsi]);
    const Eigen::Isometry3d tip = robot.tip_pose(q);
    const Eigen::Isometry3d oct = robot.oct_pose(q);
    EXPECT_LT((tip.translation() - q[kInsertion] * d).norm(), 1e-12);
    EXPECT_LT((tip.linear().col(2) - d).norm(), 1e-12);  // the tool axis is +z of the tip frame
    EXPECT_LT((oct.translation() - tip.translation()).norm(), 1e-12);
    EXPECT_LT((oct.linear().col(2) - d).norm(), 1e-12);
    EXPECT_LT((robot.tip_position(q) - tip_position(q[kPhi], q[kPsi], q[kInsertion])).norm(),
              1e-12);
  }
  // Roll turns the tool about its own axis only.
  const JointVector a{0.3, -0.2, 0.0, 10.0}, b{0.3, -0.2, 1.0, 10.0};
  EXPECT_LT((robot.tip_position(a) - robot.tip_position(b)).norm(), 1e-12);
  EXPECT_GT((robot.tip_pose(a).linear().col(0) - robot.tip_pose(b).linear().col(0)).norm(), 0.5);
}

TEST(RobotModel, LimitsComeFromTheUrdfInMillimetres) {
  const RobotModel robot = RobotModel::load(kUrdf);
  EXPECT_DOUBLE_EQ(robot.limits(kPsi).lower, -1.35);
  EXPECT_DOUBLE_EQ(robot.limits(kPsi).upper, 1.35);
  EXPECT_DOUBLE_EQ(robot.limits(kPhi).velocity, 1.5);
  EXPECT_DOUBLE_EQ(robot.limits(kPhi).acceleration, 6.0);  // URDF effort = acceleration limit
  EXPECT_DOUBLE_EQ(robot.limits(kRoll).velocity, 3.0);
  EXPECT_DOUBLE_EQ(robot.limits(kInsertion).lower, 0.0);
  EXPECT_DOUBLE_EQ(robot.limits(kInsertion).upper, 24.0);
  EXPECT_DOUBLE_EQ(robot.limits(kInsertion).velocity, 10.0);
  EXPECT_DOUBLE_EQ(robot.limits(kInsertion).acceleration, 50.0);
  EXPECT_TRUE(robot.within_limits({0.0, 0.0, 0.0, 12.0}));
  EXPECT_FALSE(robot.within_limits({1.4, 0.0, 0.0, 12.0}));
  EXPECT_FALSE(robot.within_limits({0.0, 0.0, 0.0, 24.5}));
  EXPECT_TRUE(robot.within_limits({0.0, 0.0, 0.0, 24.4}, 0.5));
  EXPECT_FALSE(robot.within_limits({std::nan(""), 0.0, 0.0, 12.0}));
}

TEST(RobotModel, MovingAJointInTheUrdfMovesTheTip) {
  const RobotModel nominal = RobotModel::load(kUrdf);
  const std::string text = read(kUrdf);
  const JointVector q{0.2, -0.4, 0.7, 12.0};

  // Insertion joint 1 mm further along its parent's x: the tip moves by that offset, turned by
  // the joints before it.
  const std::string moved_path = write_temp(
      replaced(text, "<child link=\"instrument\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
               "<child link=\"instrument\"/>\n    <origin xyz=\"0.001 0 0\" rpy=\"0 0 0\"/>"),
      "moved");
  const RobotModel moved = RobotModel::load(moved_path);
  const Eigen::Matrix3d before_insertion = nominal.tip_pose({q[0], q[1], q[2], 0.0}).linear();
  const Eigen::Vector3d expected =
      nominal.tip_position(q) + before_insertion * Eigen::Vector3d(1.0, 0, 0);
  EXPECT_LT((moved.tip_position(q) - expected).norm(), 1e-12);

  // A rotated phi axis changes the direction itself.
  const std::string tilted_path =
      write_temp(replaced(text, "<axis xyz=\"0 1 0\"/>", "<axis xyz=\"0 1 0.2\"/>"), "tilted");
  const RobotModel tilted = RobotModel::load(tilted_path);
  const Eigen::Vector3d by_hand =
      Eigen::AngleAxisd(q[kPsi], -Eigen::Vector3d::UnitX()) *
      (Eigen::AngleAxisd(q[kPhi], Eigen::Vector3d(0, 1, 0.2).normalized()) *
       (Eigen::AngleAxisd(q[kRoll], Eigen::Vector3d::UnitZ()) *
        Eigen::Vector3d(0, 0, q[kInsertion])));
  EXPECT_LT((tilted.tip_position(q) - by_hand).norm(), 1e-12);
  EXPECT_GT((tilted.tip_position(q) - nominal.tip_position(q)).norm(), 0.05);
  // Both load, but neither is an RCM robot about the entry point, which the safety check and
  // the simulator need (they refuse it with this message).
  EXPECT_EQ(nominal.rcm_problem(), "");
  EXPECT_EQ(moved.rcm_problem(), moved_path +
                                     ": the tool tip is not on the insertion axis at the insertion "
                                     "depth (not an RCM robot about the entry point)");
  EXPECT_NE(tilted.rcm_problem(), "");

  // The OCT frame follows its own mount.
  const std::string oct_path =
      write_temp(replaced(text, "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\"",
                          "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 -0.0005\""),
                 "oct");
  const RobotModel oct = RobotModel::load(oct_path);
  EXPECT_LT(
      (oct.oct_pose(q).translation() - (nominal.tip_position(q) - 0.5 * direction(q[0], q[1])))
          .norm(),
      1e-12);
  EXPECT_LT((oct.tip_position(q) - nominal.tip_position(q)).norm(), 1e-12);
  for (const std::string& p : {moved_path, tilted_path, oct_path}) std::filesystem::remove(p);
}

TEST(RobotModel, ErrorsNameTheFileAndTheJoint) {
  const std::string text = read(kUrdf);
  std::string path;
  const std::string message = load_error(replaced(text, "name=\"roll\"", "name=\"rol\""), &path);
  EXPECT_NE(message.find(path), std::string::npos) << message;
  EXPECT_NE(message.find("roll"), std::string::npos) << message;
  // urdfdom refuses the first three itself, naming the joint only on stderr: the error names it.
  const std::string limit =
      "<limit lower=\"0.0\" upper=\"0.024\" velocity=\"0.010\" effort=\"0.050\"/>";
  const std::pair<const char*, const char*> bad_limits[] = {
      {"", "missing <limit>"},
      {"<limit lower=\"0.0\" upper=\"0.024\" effort=\"0.050\"/>", "<limit> has no velocity"},
      {"<limit lower=\"0.0\" upper=\"nan\" velocity=\"0.010\" effort=\"0.050\"/>",
       "upper \"nan\" is not a finite number"},
      // These urdfdom takes, the missing limit as 0: the robot moved within [0, upper].
      {"<limit lowr=\"0.0\" upper=\"0.024\" velocity=\"0.010\" effort=\"0.050\"/>",
       "<limit> has no lower"},
      {"<limit lower=\"0.0\" uper=\"0.024\" velocity=\"0.010\" effort=\"0.050\"/>",
       "<limit> has no upper"}};
  for (const auto& [replacement, expected] : bad_limits) {
    const std::string message = load_error(replaced(text, limit, replacement));
    EXPECT_NE(message.find("joint 'insertion': "), std::string::npos) << message;
    EXPECT_NE(message.find(expected), std::string::npos) << message;
  }
  // XML's other quote is as good, and a joint commented out is no joint: the check reads the
  // one urdfdom reads.
  const std::string single_quoted =
      "<limit lower='0.0' upper='0.024' velocity='0.010' effort='0.050'/>";
  EXPECT_EQ(load_error(replaced(text, limit, single_quoted)), "");
  EXPECT_NE(load_error(replaced(text, limit,
                                "<limit lowr='0.0' upper='0.024' velocity='0.010' "
                                "effort='0.050'/>"))
                .find("joint 'insertion': <limit> has no lower"),
            std::string::npos);
  const std::string commented_out =
      "<!-- <joint name=\"insertion\" type=\"prismatic\"><limit upper=\"1\"/></joint> -->\n";
  EXPECT_EQ(load_error(replaced(text, "<joint name=\"insertion\"",
                                commented_out + "<joint name=\"insertion\"")),
            "");
}

// urdfdom says why it refuses a file only on stderr: "not a valid URDF (check_urdf explains
// why)" was all the error said of a broken tag or a joint declared twice.
TEST(RobotModel, WhatUrdfdomSaysOfABrokenFileIsInTheError) {
  const std::string text = read(kUrdf);
  const std::pair<std::string, std::string> broken[] = {
      {replaced(text, "</robot>", "<link name=\"extra\">\n</robot>"), "(urdfdom: "},
      {replaced(text, "<joint name=\"roll\"", "<joint name=\"phi\""), "phi"},
      // Not XML, or no robot: "joint 'phi': missing" named a symptom.
      {"robot: {joints: 4}\n", "not a URDF: no <robot> element"},
      {"<?xml version=\"1.0\"?>\n<robots name=\"x\"/>\n", "not a URDF: no <robot> element"}};
  for (const auto& [bad_text, expected] : broken) {
    const std::string message = load_error(bad_text);
    EXPECT_NE(message.find("(urdfdom: "), std::string::npos) << message;
    EXPECT_NE(message.find(expected), std::string::npos) << message;
  }
}

// Limits and a mount that parse but make no sense for this robot. Wide direction limits made
// the mapper's prior span millions of control points (a hang, gigabytes), and a beam turned
// back ran a whole procedure on readings of the wrong side.
TEST(RobotModel, NonsenseForAnRcmRobotIsAnErrorNamingTheJoint) {
  const std::string text = read(kUrdf);
  const std::pair<std::pair<std::string, std::string>, std::string> cases[] = {
      {{"<limit lower=\"-1.35\" upper=\"1.35\" velocity=\"1.5\" effort=\"6.0\"/>",
        "<limit lower=\"-100\" upper=\"100\" velocity=\"1.5\" effort=\"6.0\"/>"},
       "joint 'psi': limits [-100, 100] rad leave [-pi/2, pi/2]"},
      {{"upper=\"0.024\"", "upper=\"5\""}, "joint 'insertion': limits [0, 5000] mm leave [0, 50]"},
      {{"lower=\"0.0\" upper=\"0.024\"", "lower=\"-0.001\" upper=\"0.024\""},
       "joint 'insertion': limits [-1, 24] mm leave [0, 50]"},
      // Finite but not physical: a slip of the unit or the decimal point, which the stop reach
      // would trust.
      {{"velocity=\"0.010\"", "velocity=\"1e300\""},
       "joint 'insertion': velocity limit 1e+300 m/s must be > 0 and at most 0.5 m/s"},
      {{"velocity=\"3.0\" effort=\"20.0\"", "velocity=\"3.0\" effort=\"20000\""},
       "joint 'roll': effort (acceleration limit) 20000 rad/s^2 must be > 0 and at most 1000 "
       "rad/s^2"},
      {{"velocity=\"3.0\"", "velocity=\"0\""},
       "joint 'roll': velocity limit 0 rad/s must be > 0 and at most 10 rad/s"},
      {{"<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
        "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"3.14159265 0 0\"/>"},
       "joint 'oct_mount': the OCT beam (the z axis of oct_sensor) is 180 degrees off the "
       "instrument's axis, at most 30 allowed"},
      {{"<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
        "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0.6 0 0\"/>"},
       "joint 'oct_mount': the OCT beam (the z axis of oct_sensor) is 34.3775 degrees off"},
      // A moving joint off both chains was accepted without a word.
      {{"</robot>",
        "  <link name=\"spare\"/>\n  <joint name=\"wrist\" type=\"revolute\">\n"
        "    <parent link=\"rcm_base\"/>\n    <child link=\"spare\"/>\n"
        "    <axis xyz=\"0 0 1\"/>\n"
        "    <limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/>\n  </joint>\n"
        "</robot>"},
       "joint 'wrist': only phi, psi, roll and insertion may move"},
      // psi hung from the tool tip: a loop of parents, which urdfdom accepts. The chain's walk
      // ran on, allocating, until memory ran out.
      {{"<joint name=\"psi\" type=\"revolute\">\n    <parent link=\"rcm_base\"/>",
        "<joint name=\"psi\" type=\"revolute\">\n    <parent link=\"tool_tip\"/>"},
       "link 'tool_tip': its chain of parent joints loops"}};
  for (const auto& [edit, expected] : cases) {
    const std::string edited = replaced(text, edit.first, edit.second);
    ASSERT_NE(edited, text) << edit.first << " is not in " << kUrdf;
    std::string path;
    const std::string message = load_error(edited, &path);
    EXPECT_NE(message.find(path + ": " + expected), std::string::npos) << message;
  }
  // A beam tilted within the allowance loads.
  const std::string tilted = write_temp(
      replaced(text, "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
               "<child link=\"oct_sensor\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0.5 0 0\"/>"),
      "tilted_oct");
  EXPECT_NO_THROW(RobotModel::load(tilted));
  std::filesystem::remove(tilted);
}

}  // namespace
}  // namespace vitreo
