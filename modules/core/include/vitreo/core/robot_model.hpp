#pragma once
// The RCM robot as described by config/robot.urdf, parsed with urdfdom. The URDF is the single
// source of truth for the kinematic chain and for joint, velocity and acceleration limits (the
// URDF `effort` of this robot is its acceleration limit); simulator, supervisor and planner all
// read the same file.
//
// Vitreo units: joints phi, psi, roll in rad and insertion in mm; positions in mm. The URDF is
// in metres and converted on load.

#include <Eigen/Geometry>
#include <array>
#include <string>
#include <vector>

namespace vitreo {

/// Joint order in every message and array: phi, psi, roll, insertion depth.
enum JointIndex : int { kPhi = 0, kPsi = 1, kRoll = 2, kInsertion = 3 };
inline constexpr int kNumJoints = 4;
using JointVector = std::array<double, kNumJoints>;

/// The joints of a message's `double joint_position[4]` (ROBOT_STATE, OCT_SCAN, ...).
inline JointVector joints_from(const double (&position)[kNumJoints]) {
  return {position[0], position[1], position[2], position[3]};
}

struct JointLimits {
  double lower = 0.0;  // rad or mm
  double upper = 0.0;
  double velocity = 0.0;      // rad/s or mm/s
  double acceleration = 0.0;  // rad/s^2 or mm/s^2
};

class RobotModel {
 public:
  /// Parses the URDF. Throws config::Error naming the file and the joint or link that is
  /// missing or wrong: the four joints phi, psi, roll (revolute) and insertion (prismatic)
  /// with limits, and the links tool_tip and oct_sensor downstream of insertion.
  static RobotModel load(const std::string& urdf_path);

  const JointLimits& limits(int joint) const { return limits_[static_cast<size_t>(joint)]; }
  const std::string& source() const { return source_; }

  /// Pose of the tool tip / OCT frame in the RCM frame [mm].
  Eigen::Isometry3d tip_pose(const JointVector& q) const { return pose(q, tip_chain_); }
  Eigen::Isometry3d oct_pose(const JointVector& q) const { return pose(q, oct_chain_); }
  Eigen::Vector3d tip_position(const JointVector& q) const { return tip_pose(q).translation(); }

  /// "" if the tool tip lies at z d(phi, psi) for insertion z (a remote centre of motion at the
  /// entry point, which the safety check, the planner and the simulator's trocar assume), else
  /// what is wrong, naming the file. load() accepts other chains (a moved or tilted joint).
  std::string rcm_problem() const;

  /// True if q is within the position limits (with a tolerance in joint units).
  bool within_limits(const JointVector& q, double tolerance = 0.0) const;
  /// How long a stop from joint velocities v takes when every joint decelerates uniformly and
  /// they all stop together, the slowest at `fraction` of its acceleration limit: the joints
  /// then stay on their straight line. The supervisor's controlled stops, the robot's own holds
  /// (fraction 1) and the check of both use it.
  double synchronized_stop_s(const JointVector& v, double fraction) const;

 private:
  struct Step {
    Eigen::Isometry3d origin;  // joint origin in its parent link [mm]
    Eigen::Vector3d axis;      // unit axis in the joint frame
    int joint = -1;            // JointIndex, or -1 for a fixed joint
    bool prismatic = false;
  };
  static Eigen::Isometry3d pose(const JointVector& q, const std::vector<Step>& chain);

  std::string source_;
  std::array<JointLimits, kNumJoints> limits_{};
  std::vector<Step> tip_chain_;
  std::vector<Step> oct_chain_;
};

}  // namespace vitreo
