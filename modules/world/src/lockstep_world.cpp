#include "vitreo/world/lockstep_world.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "vitreo/core/channels.hpp"

namespace vitreo::world {
namespace {

AuthKey key_from_seed(uint64_t seed) {
  std::mt19937_64 rng(seed ^ 0x5eed5eed5eedULL);
  std::vector<uint8_t> bytes(32);
  for (auto& b : bytes) b = static_cast<uint8_t>(rng() & 0xff);
  return AuthKey::from_bytes(std::move(bytes));
}

}  // namespace

const char* node_name(NodeId node) {
  switch (node) {
    case NodeId::kRobotSim:
      return "robot_sim";
    case NodeId::kMapper:
      return "mapper";
    case NodeId::kPlanner:
      return "planner";
    case NodeId::kSupervisor:
      return "supervisor";
    case NodeId::kCount:
      break;
  }
  return "unknown";
}

struct LockstepWorld::Endpoint {
  struct Tap {
    LockstepWorld* world;
    int index;
    void handle(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
      world->on_tap(index, channel, buffer->data, buffer->data_size);
    }
  };
  std::unique_ptr<lcm::LCM> lcm = std::make_unique<lcm::LCM>("memq://");
  std::deque<std::pair<std::string, std::vector<uint8_t>>> echoes;  // our own injections
  bool present = false;                                             // the node exists in this world
  bool stopped = false;
  Tap tap{nullptr, 0};
};

LockstepWorld::LockstepWorld(const SystemConfig& config, const WorldOptions& options)
    : config_(config),
      robot_(RobotModel::load(config.robot_urdf)),
      key_(key_from_seed(config.seed)),
      period_us_(static_cast<int64_t>(std::llround(1e6 / config.robot_sim.control_rate_hz))),
      operator_signer_(key_) {
  for (int i = 0; i < static_cast<int>(NodeId::kCount); ++i) {
    endpoints_.push_back(std::make_unique<Endpoint>());
    if (!endpoints_.back()->lcm->good()) throw std::runtime_error("lockstep world: memq:// failed");
  }
  auto lcm_of = [&](NodeId id) { return endpoints_[static_cast<size_t>(id)]->lcm.get(); };
  sim_ = std::make_unique<RobotSimNode>(lcm_of(NodeId::kRobotSim), config_, robot_, key_, 0.0);
  endpoints_[static_cast<size_t>(NodeId::kRobotSim)]->present = true;
  if (options.run_mapper) {
    mapper_ = std::make_unique<MapperNode>(lcm_of(NodeId::kMapper), config_, robot_);
    endpoints_[static_cast<size_t>(NodeId::kMapper)]->present = true;
  }
  if (options.run_planner) {
    planner_ =
        std::make_unique<PlannerNode>(lcm_of(NodeId::kPlanner), config_, robot_, options.planning);
    endpoints_[static_cast<size_t>(NodeId::kPlanner)]->present = true;
  }
  supervisor_ = std::make_unique<SupervisorNode>(lcm_of(NodeId::kSupervisor), config_, robot_, key_,
                                                 options.supervisor_mesh);
  std::mt19937_64 session(config.seed ^ 0x5e55105ULL);
  supervisor_->set_session_id(static_cast<int64_t>(session() & 0x7fffffffffffffffULL));
  endpoints_[static_cast<size_t>(NodeId::kSupervisor)]->present = true;
  for (size_t i = 0; i < endpoints_.size(); ++i) {
    Endpoint& e = *endpoints_[i];
    e.tap = {this, static_cast<int>(i)};
    lcm::Subscription* tap = e.lcm->subscribe(".*", &Endpoint::Tap::handle, &e.tap);
    tap->setQueueCapacity(1 << 20);  // the router must see everything; LCM drops on a full queue
  }
}

LockstepWorld::~LockstepWorld() = default;

void LockstepWorld::on_tap(int index, const std::string& channel, const void* data, size_t size) {
  Endpoint& e = *endpoints_[static_cast<size_t>(index)];
  const auto* bytes = static_cast<const uint8_t*>(data);
  if (!e.echoes.empty() && e.echoes.front().first == channel &&
      e.echoes.front().second.size() == size &&
      std::equal(bytes, bytes + size, e.echoes.front().second.begin())) {
    e.echoes.pop_front();  // something the router delivered here, not the node's own
    return;
  }
  if (!e.present || e.stopped) return;
  Packet packet;
  packet.channel = channel;
  packet.bytes.assign(bytes, bytes + size);
  packet.from = index;
  packet.utime = utime_;
  route(std::move(packet));
}

void LockstepWorld::route(Packet packet) {
  for (const Hook& h : hooks_) {
    if (!h.channel.empty() && h.channel != packet.channel) continue;
    int64_t delay_us = 0;
    const Verdict verdict = h.hook(&packet, &delay_us);
    if (verdict == Verdict::kDrop) return;
    if (verdict == Verdict::kDelay) {
      delayed_.push_back({utime_ + delay_us, std::move(packet)});
      return;
    }
  }
  forward(packet, packet.from);
}

void LockstepWorld::forward(const Packet& packet, int except) {
  observe(packet);
  for (size_t i = 0; i < endpoints_.size(); ++i) {
    Endpoint& e = *endpoints_[i];
    if (static_cast<int>(i) == except || !e.present || e.stopped) continue;
    e.echoes.emplace_back(packet.channel, packet.bytes);
    e.lcm->publish(packet.channel, packet.bytes.data(), static_cast<unsigned>(packet.bytes.size()));
  }
}

void LockstepWorld::observe(const Packet& packet) {
  const void* data = packet.bytes.data();
  const size_t size = packet.bytes.size();
  if (packet.channel == channels::kSimTruth) {
    if (decode_checked(data, size, &truth_) == Reason::kNone) {
      min_truth_mm_ = std::min(min_truth_mm_, truth_.tip_retina_distance_mm);
      min_lens_mm_ = std::min(min_lens_mm_, truth_.shaft_lens_clearance_mm);
      entered_trocar_ = entered_trocar_ || truth_.tip_in_trocar;
      truth_seen_ = true;
    }
  } else if (packet.channel == channels::kSupervisorStatus) {
    vitreo::supervisor_status_t s{};
    if (decode_checked(data, size, &s) == Reason::kNone) status_ = s;
  } else if (packet.channel == channels::kRobotState) {
    vitreo::robot_state_t s{};
    if (decode_checked(data, size, &s) == Reason::kNone) state_ = s;
  } else if (packet.channel == channels::kRobotCommand) {
    vitreo::robot_command_t c{};
    if (decode_checked(data, size, &c) == Reason::kNone) {
      command_ = c;
      ++commands_seen_;
    }
  }
  for (auto& [channel, f] : listeners_) {
    if (channel.empty() || channel == packet.channel) f(packet.channel, packet.bytes);
  }
}

void LockstepWorld::deliver_all() {
  bool progressed = true;
  while (progressed) {
    progressed = false;
    for (auto& e : endpoints_) {
      while (e->lcm->handleTimeout(0) > 0) progressed = true;
    }
  }
}

void LockstepWorld::step() {
  // Delayed packets whose time has come go out before the tick.
  for (auto it = delayed_.begin(); it != delayed_.end();) {
    if (it->release_us <= utime_ + period_us_) {
      const Packet packet = std::move(it->packet);
      it = delayed_.erase(it);
      forward(packet, packet.from);
    } else {
      ++it;
    }
  }
  sim_->tick();
  utime_ = sim_->utime();
  deliver_all();
  if (stand_in_model_ && stand_in_period_us_ > 0 && utime_ >= next_stand_in_us_) {
    next_stand_in_us_ = utime_ + stand_in_period_us_;
    inject_model(*stand_in_model_);
    inject_mapper_status(movement_suspected_);
  }
  if (!endpoints_[static_cast<size_t>(NodeId::kSupervisor)]->stopped) {
    supervisor_->on_clock(utime_);
    supervisor_->service();
    deliver_all();
  }
}

void LockstepWorld::run_for(double seconds) {
  const int64_t end = utime_ + static_cast<int64_t>(std::llround(seconds * 1e6));
  while (utime_ < end) step();
}

bool LockstepWorld::run_until(const std::function<bool()>& predicate, double max_seconds) {
  // Any time left, however little, is at least one step: a caller looping until its deadline
  // with less than half a microsecond left would otherwise loop for ever.
  const int64_t end =
      utime_ + (max_seconds > 0.0
                    ? std::max<int64_t>(1, static_cast<int64_t>(std::llround(max_seconds * 1e6)))
                    : 0);
  while (utime_ < end) {
    step();
    if (predicate()) return true;
  }
  return predicate();
}

int LockstepWorld::add_fault(const std::string& channel, FaultHook hook) {
  hooks_.push_back({next_hook_, channel, std::move(hook)});
  return next_hook_++;
}

void LockstepWorld::remove_fault(int id) {
  hooks_.erase(
      std::remove_if(hooks_.begin(), hooks_.end(), [id](const Hook& h) { return h.id == id; }),
      hooks_.end());
}

int LockstepWorld::drop_between(const std::string& channel, double from_s, double until_s) {
  const int64_t from = static_cast<int64_t>(std::llround(from_s * 1e6));
  const int64_t until = static_cast<int64_t>(std::llround(until_s * 1e6));
  return add_fault(channel, [from, until](Packet* p, int64_t*) {
    return p->utime >= from && p->utime < until ? Verdict::kDrop : Verdict::kDeliver;
  });
}

void LockstepWorld::stop_node(NodeId node) {
  endpoints_[static_cast<size_t>(node)]->stopped = true;
}
void LockstepWorld::resume_node(NodeId node) {
  endpoints_[static_cast<size_t>(node)]->stopped = false;
}

void LockstepWorld::inject(const std::string& channel, const std::vector<uint8_t>& bytes) {
  Packet packet;
  packet.channel = channel;
  packet.bytes = bytes;
  packet.utime = utime_;
  forward(packet, -1);
  deliver_all();
}

int64_t LockstepWorld::inject_model(const RetinaModel& model) {
  vitreo::retina_model_t msg{};
  model.fill_message(&msg);
  msg.utime = utime_;
  msg.seq = model_seq_++;
  msg.last_scan_seq = -1;
  msg.scans_used = 0;
  last_injected_model_seq_ = msg.seq;
  inject_message(channels::kRetinaModel, msg);
  return msg.seq;
}

void LockstepWorld::inject_mapper_status(bool patient_movement_suspected) {
  vitreo::mapper_status_t msg{};
  msg.utime = utime_;
  msg.seq = mapper_status_seq_++;
  msg.model_seq = last_injected_model_seq_;
  msg.patient_movement_suspected = patient_movement_suspected;
  inject_message(channels::kMapperStatus, msg);
}

int64_t LockstepWorld::inject_trajectory(const std::vector<Waypoint>& waypoints, int8_t phase,
                                         bool final_segment) {
  vitreo::trajectory_t msg{};
  waypoints_to_message(waypoints, &msg);
  msg.utime = utime_;
  msg.seq = trajectory_seq_++;
  msg.model_seq = last_injected_model_seq_;
  msg.phase = phase;
  msg.final_segment = final_segment;
  inject_message(channels::kTrajectory, msg);
  return msg.seq;
}

void LockstepWorld::stand_in_mapper(const RetinaModel& model, double rate_hz) {
  stand_in_model_ = std::make_unique<RetinaModel>(model);
  stand_in_period_us_ = rate_hz > 0.0 ? static_cast<int64_t>(std::llround(1e6 / rate_hz)) : 0;
  next_stand_in_us_ = utime_;
}

void LockstepWorld::send_operator(int8_t command) {
  vitreo::operator_command_t msg{};
  operator_seq_ = std::max(operator_seq_ + 1, status_.last_operator_seq + 1);
  msg.seq = operator_seq_;
  msg.session_id = status_.session_id;
  msg.status_utime = status_.utime;
  msg.command = command;
  operator_signer_.sign(&msg);
  inject_message(channels::kOperator, msg);
}

bool LockstepWorld::operator_request(int8_t command, double max_seconds) {
  send_operator(command);
  const int64_t seq = operator_seq_;
  run_until([&] { return status_.operator_reply_seq == seq; }, max_seconds);
  return status_.operator_reply_seq == seq && status_.operator_accepted;
}

void LockstepWorld::reset_truth_minimum() {
  min_truth_mm_ = 1e9;
  min_lens_mm_ = 1e9;
  entered_trocar_ = false;
  truth_seen_ = false;
}

void LockstepWorld::on_channel(
    const std::string& channel,
    std::function<void(const std::string&, const std::vector<uint8_t>&)> f) {
  listeners_.emplace_back(channel, std::move(f));
}

}  // namespace vitreo::world
