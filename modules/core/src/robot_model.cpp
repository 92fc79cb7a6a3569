#include "vitreo/core/robot_model.hpp"

#include <console_bridge/console.h>
#include <urdf_model/model.h>
#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <sstream>
#include <utility>

#include "vitreo/core/config.hpp"
#include "vitreo/core/files.hpp"
#include "vitreo/core/geometry.hpp"

namespace vitreo {
namespace {

constexpr double kMetresToMm = 1000.0;
constexpr double kMaxInsertionMm = 50.0;  // twice the deepest eye's axial length
constexpr double kMaxOctTiltDeg = 30.0;   // the OCT looks ahead along the instrument
// Caps on a joint's speed and acceleration, in Vitreo's units (rad or mm). Far above what an
// instrument inside an eye is ever asked for (the default robot's 1.5-3 rad/s, 10 mm/s), they
// catch a slip of the unit or the decimal point: the supervisor's stop reach trusts the
// acceleration limit, and a robot that claims 1e300 would stop in no distance at all.
constexpr double kMaxAngularVelocity = 10.0;         // rad/s
constexpr double kMaxAngularAcceleration = 1000.0;   // rad/s^2
constexpr double kMaxInsertionVelocityMm = 500.0;    // mm/s
constexpr double kMaxInsertionAccelerationMm = 5e4;  // mm/s^2

const char* const kJointNames[kNumJoints] = {"phi", "psi", "roll", "insertion"};

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw config::Error(file + ": " + what);
}

// urdfdom says why it refuses a file only through console_bridge, on stderr: its errors are kept
// for the message while it parses (its other messages go to the console as before). The
// handler is process-wide: models are loaded at start-up, not from two threads at once.
class UrdfErrors : public console_bridge::OutputHandler {
 public:
  UrdfErrors() { console_bridge::useOutputHandler(this); }
  ~UrdfErrors() override { console_bridge::restorePreviousOutputHandler(); }
  UrdfErrors(const UrdfErrors&) = delete;
  UrdfErrors& operator=(const UrdfErrors&) = delete;

  void log(const std::string& text, console_bridge::LogLevel level, const char* file,
           int line) override {
    if (level < console_bridge::CONSOLE_BRIDGE_LOG_ERROR) {
      console_.log(text, level, file, line);
      return;
    }
    std::string clean = text;
    while (!clean.empty() && std::isspace(static_cast<unsigned char>(clean.back())))
      clean.pop_back();
    text_ += (text_.empty() ? "" : "; ") + clean;
  }
  /// " (urdfdom: ...)", or "" if it said nothing.
  std::string said() const { return text_.empty() ? "" : " (urdfdom: " + text_ + ")"; }

 private:
  console_bridge::OutputHandlerSTD console_;
  std::string text_;
};

Eigen::Isometry3d to_isometry(const urdf::Pose& pose) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.translation() =
      kMetresToMm * Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  t.linear() =
      Eigen::Quaterniond(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z)
          .normalized()
          .toRotationMatrix();
  return t;
}

// The URDF's text without its comments: a joint commented out is no joint.
std::string without_comments(const std::string& text) {
  return std::regex_replace(text, std::regex("<!--[\\s\\S]*?-->"), "");
}

// The element of the joint called `name` in the text (XML allows either quote), or none.
bool find_joint(const std::string& text, const std::string& name, std::smatch* joint) {
  const std::regex element("<joint\\b[^>]*\\bname\\s*=\\s*([\"'])" + name +
                           "\\1[^>]*>([\\s\\S]*?)</joint>");
  return std::regex_search(text, *joint, element);
}

// What is wrong with a joint's <limit> in the URDF text (without comments), or "" (its four
// attributes must be there, finite numbers).
std::string limit_problem(const std::string& text, const std::string& name) {
  std::smatch joint;
  if (!find_joint(text, name, &joint)) return "";
  const std::string body = joint[2];
  std::smatch limit;
  if (!std::regex_search(body, limit, std::regex("<limit\\b[^>]*>"))) return "missing <limit>";
  const std::string tag = limit[0];
  // urdfdom requires velocity and effort, but defaults a missing lower or upper to 0: a
  // misspelt `lowr=` left roll limited to [0, 3.14] without a word.
  for (const char* attribute : {"lower", "upper", "velocity", "effort"}) {
    std::smatch value;
    const std::regex quoted(std::string("\\b") + attribute + "\\s*=\\s*([\"'])([\\s\\S]*?)\\1");
    if (!std::regex_search(tag, value, quoted)) return std::string("<limit> has no ") + attribute;
    char* end = nullptr;
    const std::string number = value[2];
    const double v = std::strtod(number.c_str(), &end);
    if (end == number.c_str() || *end != '\0' || !std::isfinite(v))
      return std::string("<limit> ") + attribute + " \"" + number + "\" is not a finite number";
  }
  return "";
}

}  // namespace

RobotModel RobotModel::load(const std::string& urdf_path) {
  if (const std::string why = why_unreadable(urdf_path); !why.empty()) {
    fail(urdf_path, "cannot read the robot description (" + why + ")");
  }
  std::ifstream in(urdf_path);
  if (!in) fail(urdf_path, "cannot read the robot description");
  std::stringstream text;
  text << in.rdbuf();
  const std::string xml = without_comments(text.str());  // for the checks urdfdom does not make
  UrdfErrors urdf_errors;
  const urdf::ModelInterfaceSharedPtr model = urdf::parseURDF(text.str());
  if (!model) {
    // Not XML, or not a robot at all: the joints below would be named missing.
    if (!std::regex_search(xml, std::regex("<robot\\b")))
      fail(urdf_path, "not a URDF: no <robot> element" + urdf_errors.said());
    // A missing joint usually breaks the tree too, and urdfdom refuses a joint without a usable
    // <limit>: name the joint rather than the symptom, and say what urdfdom said.
    for (const char* name : kJointNames) {
      std::smatch joint;
      if (!find_joint(xml, name, &joint))
        fail(urdf_path, std::string("joint '") + name + "': missing" + urdf_errors.said());
      if (const std::string problem = limit_problem(xml, name); !problem.empty())
        fail(urdf_path, std::string("joint '") + name + "': " + problem);
    }
    fail(urdf_path, "not a valid URDF" + (urdf_errors.said().empty()
                                              ? std::string(" (check_urdf explains why)")
                                              : urdf_errors.said()));
  }

  // Also those off both chains: a moving part the kinematics ignore is no robot it describes.
  for (const auto& [name, joint] : model->joints_) {
    const bool ours =
        std::find(std::begin(kJointNames), std::end(kJointNames), name) != std::end(kJointNames);
    if (!ours && joint->type != urdf::Joint::FIXED)
      fail(urdf_path, "joint '" + name + "': only phi, psi, roll and insertion may move");
  }

  RobotModel robot;
  robot.source_ = urdf_path;
  for (int j = 0; j < kNumJoints; ++j) {
    const std::string name = kJointNames[j];
    const urdf::JointConstSharedPtr joint = model->getJoint(name);
    if (!joint) fail(urdf_path, "joint '" + name + "': missing");
    const bool want_prismatic = j == kInsertion;
    const bool is_prismatic = joint->type == urdf::Joint::PRISMATIC;
    const bool is_revolute = joint->type == urdf::Joint::REVOLUTE;
    if (want_prismatic ? !is_prismatic : !is_revolute) {
      fail(urdf_path,
           "joint '" + name + "': must be " + (want_prismatic ? "prismatic" : "revolute"));
    }
    if (!joint->limits) fail(urdf_path, "joint '" + name + "': missing <limit>");
    if (const std::string problem = limit_problem(xml, name); !problem.empty())
      fail(urdf_path, "joint '" + name + "': " + problem);
    const double scale = want_prismatic ? kMetresToMm : 1.0;
    JointLimits& limits = robot.limits_[static_cast<size_t>(j)];
    limits.lower = joint->limits->lower * scale;
    limits.upper = joint->limits->upper * scale;
    limits.velocity = joint->limits->velocity * scale;
    limits.acceleration = joint->limits->effort * scale;
    if (!(limits.upper > limits.lower))
      fail(urdf_path, "joint '" + name + "': upper limit <= lower");
    // The direction angles about the entry point: past a right angle the tool would point back
    // out of the eye (and the model's domain, which spans these limits, would grow without
    // bound: limits of +-100 rad made the mapper's prior take gigabytes).
    if ((j == kPhi || j == kPsi) && (limits.lower < -M_PI_2 || limits.upper > M_PI_2)) {
      fail(urdf_path, "joint '" + name + "': limits [" + config::format_number(limits.lower) +
                          ", " + config::format_number(limits.upper) + "] rad leave [-pi/2, pi/2]");
    }
    if (j == kInsertion && (limits.lower < 0.0 || limits.upper > kMaxInsertionMm)) {
      fail(urdf_path,
           "joint 'insertion': limits [" + config::format_number(limits.lower) + ", " +
               config::format_number(limits.upper) + "] mm leave [0, " +
               config::format_number(kMaxInsertionMm) +
               "] (the depth from the entry point: never negative, and no eye is deeper)");
    }
    const double max_velocity = want_prismatic ? kMaxInsertionVelocityMm : kMaxAngularVelocity;
    const double max_acceleration =
        want_prismatic ? kMaxInsertionAccelerationMm : kMaxAngularAcceleration;
    // In the URDF's units, as the file has them.
    const char* unit = want_prismatic ? " m/s" : " rad/s";
    if (!(limits.velocity > 0.0 && limits.velocity <= max_velocity)) {
      fail(urdf_path, "joint '" + name + "': velocity limit " +
                          config::format_number(joint->limits->velocity) + unit +
                          " must be > 0 and at most " +
                          config::format_number(max_velocity / scale) + unit);
    }
    if (!(limits.acceleration > 0.0 && limits.acceleration <= max_acceleration)) {
      fail(urdf_path, "joint '" + name + "': effort (acceleration limit) " +
                          config::format_number(joint->limits->effort) + unit +
                          "^2 must be > 0 and at most " +
                          config::format_number(max_acceleration / scale) + unit + "^2");
    }
  }

  auto chain_to = [&](const std::string& link_name) {
    const urdf::LinkConstSharedPtr link = model->getLink(link_name);
    if (!link) fail(urdf_path, "link '" + link_name + "': missing");
    std::vector<Step> reversed;
    std::array<bool, kNumJoints> seen{};
    for (urdf::LinkConstSharedPtr l = link; l->parent_joint; l = l->getParent()) {
      // A chain longer than the model has links comes back to a link it passed: urdfdom does
      // not refuse such a loop, and the walk ran on for ever, allocating.
      if (reversed.size() >= model->links_.size()) {
        const std::string through = l->name;
        // The loop's links own each other (child_links are shared): free them, or the model
        // leaks once this error drops it.
        for (const auto& entry : model->links_) {
          entry.second->child_links.clear();
          entry.second->child_joints.clear();
        }
        fail(urdf_path, "link '" + link_name + "': its chain of parent joints loops (through '" +
                            through + "')");
      }
      const urdf::Joint& joint = *l->parent_joint;
      Step step;
      step.origin = to_isometry(joint.parent_to_joint_origin_transform);
      step.axis = Eigen::Vector3d(joint.axis.x, joint.axis.y, joint.axis.z);
      for (int j = 0; j < kNumJoints; ++j) {
        if (joint.name == kJointNames[j]) {
          step.joint = j;
          seen[static_cast<size_t>(j)] = true;
        }
      }
      if (step.joint >= 0) {
        if (step.axis.norm() < 1e-9) fail(urdf_path, "joint '" + joint.name + "': zero axis");
        step.axis.normalize();
      }
      step.prismatic = joint.type == urdf::Joint::PRISMATIC;
      reversed.push_back(step);
    }
    for (int j = 0; j < kNumJoints; ++j) {
      if (!seen[static_cast<size_t>(j)]) {
        fail(urdf_path,
             "link '" + link_name + "': joint '" + kJointNames[j] + "' is not on its chain");
      }
    }
    return std::vector<Step>(reversed.rbegin(), reversed.rend());
  };
  robot.tip_chain_ = chain_to("tool_tip");
  robot.oct_chain_ = chain_to("oct_sensor");
  // The OCT must look ahead of the tip, into the eye: a beam turned back (a mount rotated by
  // pi) gave readings of the wrong side that the mapper rejected by the thousand.
  JointVector deep{}, shallow{};
  for (int j = 0; j < kNumJoints; ++j) {
    const JointLimits& l = robot.limits(j);
    deep[static_cast<size_t>(j)] = shallow[static_cast<size_t>(j)] = 0.5 * (l.lower + l.upper);
  }
  deep[kInsertion] = robot.limits(kInsertion).upper;
  shallow[kInsertion] = robot.limits(kInsertion).lower;
  const Eigen::Vector3d ahead =
      (robot.tip_position(deep) - robot.tip_position(shallow)).normalized();
  const double off_deg =
      std::acos(std::clamp(ahead.dot(robot.oct_pose(deep).linear().col(2)), -1.0, 1.0)) * 180.0 /
      M_PI;
  if (!(off_deg <= kMaxOctTiltDeg)) {
    fail(urdf_path,
         "joint 'oct_mount': the OCT beam (the z axis of oct_sensor) is " +
             config::format_number(off_deg) + " degrees off the instrument's axis, at most " +
             config::format_number(kMaxOctTiltDeg) + " allowed (it must look ahead of the tip)");
  }
  return robot;
}

std::string RobotModel::rcm_problem() const {
  const JointVector probes[] = {
      {0.0, 0.0, 0.0, 10.0}, {0.4, -0.3, 1.0, 7.0}, {-0.8, 0.6, -2.0, 20.0}};
  for (const JointVector& q : probes) {
    const Eigen::Vector3d expected = q[kInsertion] * direction(q[kPhi], q[kPsi]);
    if ((tip_position(q) - expected).norm() > 1e-6) {
      return source_ +
             ": the tool tip is not on the insertion axis at the insertion depth (not "
             "an RCM robot about the entry point)";
    }
  }
  return "";
}

Eigen::Isometry3d RobotModel::pose(const JointVector& q, const std::vector<Step>& chain) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  for (const Step& step : chain) {
    t = t * step.origin;
    if (step.joint < 0) continue;
    const double value = q[static_cast<size_t>(step.joint)];
    if (step.prismatic) {
      t.translation() += t.linear() * (step.axis * value);
    } else {
      t.linear() = t.linear() * Eigen::AngleAxisd(value, step.axis).toRotationMatrix();
    }
  }
  return t;
}

double RobotModel::synchronized_stop_s(const JointVector& v, double fraction) const {
  double duration = 0.0;
  for (int j = 0; j < kNumJoints; ++j) {
    duration = std::max(duration,
                        std::abs(v[static_cast<size_t>(j)]) / (fraction * limits(j).acceleration));
  }
  return duration;
}

bool RobotModel::within_limits(const JointVector& q, double tolerance) const {
  for (int j = 0; j < kNumJoints; ++j) {
    const JointLimits& l = limits_[static_cast<size_t>(j)];
    const double v = q[static_cast<size_t>(j)];
    if (!std::isfinite(v) || v < l.lower - tolerance || v > l.upper + tolerance) return false;
  }
  return true;
}

}  // namespace vitreo
