#pragma once
// The lockstep world (docs/architecture.md): the four real node classes in one process, each on
// its own in-memory LCM (memq://), joined by a router that plays the multicast bus. A virtual
// clock ticks the simulator one control period at a time; between ticks every message in flight
// is delivered until all nodes are quiet, so a run is bit-for-bit repeatable for a given seed.
//
// Because every message passes the router, faults can be injected on the bus itself: drop,
// delay or corrupt any message on a channel, forge one from outside (as an intruder would),
// stop a node (it neither sends nor receives), or stand in for a node (inject models, mapper
// reports or trajectories directly). SIM_TRUTH is read here for assertions and reports; no node
// reads it.

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/mapper/mapper_node.hpp"
#include "vitreo/mapper_status_t.hpp"
#include "vitreo/operator_command_t.hpp"
#include "vitreo/planner/planner_node.hpp"
#include "vitreo/robot_command_t.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"
#include "vitreo/robot_state_t.hpp"
#include "vitreo/sim_truth_t.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"
#include "vitreo/supervisor_status_t.hpp"

namespace vitreo::world {

enum class NodeId : int { kRobotSim = 0, kMapper, kPlanner, kSupervisor, kCount };
const char* node_name(NodeId node);

struct WorldOptions {
  bool run_mapper = true;   // false: the test stands in for it (inject_model, inject_mapper_status)
  bool run_planner = true;  // false: the test stands in for it (inject_trajectory)
  // kBackground: the planner plans on its own thread while the world runs on (as in the
  // process; the world is then no longer deterministic).
  PlannerNode::Planning planning = PlannerNode::Planning::kInline;
  // kBackground: the supervisor builds each model's mesh on its own thread, as in the process;
  // the world takes it at the first step after it is done (and is no longer deterministic).
  SupervisorNode::MeshBuild supervisor_mesh = SupervisorNode::MeshBuild::kInline;
};

/// A message on the bus, as a fault hook sees it.
struct Packet {
  std::string channel;
  std::vector<uint8_t> bytes;
  int from = -1;      // NodeId of the sender, -1 for injected messages
  int64_t utime = 0;  // robot time it was sent
};

/// What a fault hook decides. kDelay holds the packet for delay_us of robot time.
enum class Verdict { kDeliver, kDrop, kDelay };
using FaultHook = std::function<Verdict(Packet* packet, int64_t* delay_us)>;

class LockstepWorld {
 public:
  /// Loads nothing itself: the configuration is the caller's (tests load config/default.yaml).
  /// The HMAC key and the supervisor's session id are derived from config.seed.
  LockstepWorld(const SystemConfig& config, const WorldOptions& options = {});
  ~LockstepWorld();
  LockstepWorld(const LockstepWorld&) = delete;
  LockstepWorld& operator=(const LockstepWorld&) = delete;

  /// One control period: release delayed packets, tick the simulator, deliver everything, run
  /// the supervisor's clock, deliver again.
  void step();
  void run_for(double seconds);
  /// Steps until predicate() holds (checked after each step) or max_seconds pass (at least one
  /// step if max_seconds > 0); returns it.
  bool run_until(const std::function<bool()>& predicate, double max_seconds);
  int64_t utime() const { return utime_; }
  double time_s() const { return static_cast<double>(utime_) * 1e-6; }

  // ---- Faults on the bus. ----
  /// Calls hook for every message on channel (empty: every channel); returns an id.
  int add_fault(const std::string& channel, FaultHook hook);
  void remove_fault(int id);
  /// Drops every message on channel sent in [from_s, until_s) of robot time.
  int drop_between(const std::string& channel, double from_s, double until_s);
  /// A stopped node neither sends nor receives (the simulator still ticks: the robot exists).
  void stop_node(NodeId node);
  void resume_node(NodeId node);
  /// Delivers bytes on channel to every node, as if from outside the system.
  void inject(const std::string& channel, const std::vector<uint8_t>& bytes);
  template <typename T>
  void inject_message(const std::string& channel, const T& msg) {
    std::vector<uint8_t> bytes(static_cast<size_t>(msg.getEncodedSize()));
    msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
    inject(channel, bytes);
  }

  // ---- Standing in for nodes. ----
  /// Publishes model as RETINA_MODEL (seq and utime filled in). Returns the seq.
  int64_t inject_model(const RetinaModel& model);
  /// The seq the next injected model carries; those after it count up from there (a mapper
  /// that restarted numbers from 0).
  void set_next_model_seq(int64_t seq) { model_seq_ = seq; }
  void inject_mapper_status(bool patient_movement_suspected);
  /// Publishes waypoints as TRAJECTORY (seq, utime, model_seq filled in). Returns the seq.
  int64_t inject_trajectory(const std::vector<Waypoint>& waypoints,
                            int8_t phase = vitreo::trajectory_t::PHASE_LAYERS,
                            bool final_segment = false);
  /// Stands in for the mapper: republishes model (and a MAPPER_STATUS carrying the patient
  /// movement flag) every 1 / rate_hz of robot time from the next step on. rate_hz 0 stops it.
  void stand_in_mapper(const RetinaModel& model, double rate_hz);
  void set_patient_movement(bool suspected) { movement_suspected_ = suspected; }
  /// Signs and sends an OPERATOR request answering the newest SUPERVISOR_STATUS.
  void send_operator(int8_t command);
  /// Sends one and runs until the supervisor answers it (or max_seconds); true if accepted.
  bool operator_request(int8_t command, double max_seconds = 0.5);

  // ---- Observation. ----
  const vitreo::sim_truth_t& truth() const { return truth_; }
  /// Smallest true tip-retina distance seen on SIM_TRUTH since the last reset_truth_minimum().
  double min_truth_distance_mm() const { return min_truth_mm_; }
  double min_truth_lens_clearance_mm() const { return min_lens_mm_; }
  bool tip_entered_trocar() const { return entered_trocar_; }
  /// Whether any SIM_TRUTH came since the start (or the last reset_truth_minimum): without one
  /// the minima above are their starting 1e9 and judge nothing.
  bool truth_seen() const { return truth_seen_; }
  void reset_truth_minimum();
  const vitreo::supervisor_status_t& supervisor_status() const { return status_; }
  const vitreo::robot_state_t& robot_state() const { return state_; }
  const vitreo::robot_command_t& last_command() const { return command_; }
  int64_t commands_seen() const { return commands_seen_; }
  /// Calls f with every message on channel that reaches the bus from a node (after faults).
  void on_channel(const std::string& channel,
                  std::function<void(const std::string&, const std::vector<uint8_t>&)> f);

  // ---- The nodes and what they share. ----
  RobotSimNode& sim() { return *sim_; }
  SupervisorNode& supervisor() { return *supervisor_; }
  MapperNode* mapper() { return mapper_.get(); }
  PlannerNode* planner() { return planner_.get(); }
  const SystemConfig& config() const { return config_; }
  const RobotModel& robot() const { return robot_; }
  const AuthKey& key() const { return key_; }
  int64_t period_us() const { return period_us_; }

 private:
  struct Endpoint;
  struct Delayed {
    int64_t release_us;
    Packet packet;
  };
  void on_tap(int endpoint, const std::string& channel, const void* data, size_t size);
  void route(Packet packet);
  void forward(const Packet& packet, int except);
  void observe(const Packet& packet);
  void deliver_all();

  SystemConfig config_;
  RobotModel robot_;
  AuthKey key_;
  int64_t period_us_;
  int64_t utime_ = 0;
  std::vector<std::unique_ptr<Endpoint>> endpoints_;
  std::unique_ptr<RobotSimNode> sim_;
  std::unique_ptr<MapperNode> mapper_;
  std::unique_ptr<PlannerNode> planner_;
  std::unique_ptr<SupervisorNode> supervisor_;
  struct Hook {
    int id;
    std::string channel;
    FaultHook hook;
  };
  std::vector<Hook> hooks_;
  int next_hook_ = 1;
  std::deque<Delayed> delayed_;
  std::vector<
      std::pair<std::string, std::function<void(const std::string&, const std::vector<uint8_t>&)>>>
      listeners_;

  vitreo::sim_truth_t truth_{};
  double min_truth_mm_ = 1e9, min_lens_mm_ = 1e9;
  bool entered_trocar_ = false;
  bool truth_seen_ = false;
  vitreo::supervisor_status_t status_{};
  vitreo::robot_state_t state_{};
  vitreo::robot_command_t command_{};
  int64_t commands_seen_ = 0;
  int64_t model_seq_ = 0, mapper_status_seq_ = 0, trajectory_seq_ = 0, operator_seq_ = 0;
  int64_t last_injected_model_seq_ = -1;
  MessageSigner operator_signer_;
  std::unique_ptr<RetinaModel> stand_in_model_;
  int64_t stand_in_period_us_ = 0, next_stand_in_us_ = 0;
  bool movement_suspected_ = false;
};

}  // namespace vitreo::world
