#include "vitreo/core/run_report.hpp"

#include <lcm/lcm-cpp.hpp>

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "vitreo/core/channel_registry.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/log_reader.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo {
namespace {

int64_t rejected_in(const vitreo::node_health_t& h) {
  return h.rejected_malformed + h.rejected_fingerprint + h.rejected_nonfinite +
         h.rejected_out_of_order + h.rejected_invalid + h.rejected_auth + h.rejected_stale;
}

std::string duration_text(double seconds) {
  const long total = std::lround(std::clamp(seconds, 0.0, 1e9));  // a crawl can predict years
  if (total < 60) return std::to_string(total) + " s";
  return std::to_string(total / 60) + " min " + std::to_string(total % 60) + " s";
}

}  // namespace

std::string planner_progress_text(const vitreo::planner_status_t& s) {
  if (s.complete) return "complete";
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(0);
  const char* what = nullptr;
  switch (s.phase) {
    case vitreo::trajectory_t::PHASE_LAYERS:
      out << "layer " << s.layer_index << " of " << s.layer_count << " ("
          << 100.0 * s.layer_progress << " % of it); ";
      what = " of the layers left";
      break;
    case vitreo::trajectory_t::PHASE_CLEANUP:
      out << "cleanup tour; ";
      what = " of the tour left";
      break;
    case vitreo::trajectory_t::PHASE_RETREAT:
      out << "final retreat; ";
      what = " of the retreat left";
      break;
    default:
      return "no path yet";
  }
  out << s.remaining_length_mm << " mm" << what
      << (std::isnan(s.expected_duration_s)
              ? ", time unknown"
              : ", about " + duration_text(s.expected_duration_s) + " of robot time");
  return out.str();
}

const char* supervisor_state_name(int state) {
  switch (state) {
    case vitreo::supervisor_status_t::STATE_IDLE:
      return "IDLE";
    case vitreo::supervisor_status_t::STATE_RUNNING:
      return "RUNNING";
    case vitreo::supervisor_status_t::STATE_HOLD:
      return "HOLD";
    case vitreo::supervisor_status_t::STATE_PAUSED:
      return "PAUSED";
    case vitreo::supervisor_status_t::STATE_RETRACT:
      return "RETRACT";
    case vitreo::supervisor_status_t::STATE_ESTOP:
      return "ESTOP";
    case vitreo::supervisor_status_t::STATE_DONE:
      return "DONE";
    default:
      return "UNKNOWN";
  }
}

RunReport report_from_log(const std::string& path) {
  LogReader log(path);
  RunReport r;
  int64_t first_utime = -1, last_utime = -1;
  int last_state = -1;
  int64_t robot_rejects = 0, mapper_rejects = 0, planner_rejects = 0, supervisor_rejects = 0;
  vitreo::sim_truth_t truth{};
  vitreo::supervisor_status_t supervisor{};
  vitreo::planner_status_t planner{};
  vitreo::coverage_t coverage{};
  vitreo::mapper_status_t mapper{};
  vitreo::robot_status_t robot{};
  vitreo::robot_state_t state{};
  for (const lcm::LogEvent* e = log.next(); e; e = log.next()) {
    const std::string channel = e->channel;
    const auto size = static_cast<size_t>(e->datalen);
    auto bad = [&](Reason reason) {
      if (reason != Reason::kNone && channel != "LCM_SELF_TEST") ++r.undecodable;
      return reason != Reason::kNone;
    };
    if (channel == channels::kSimTruth) {
      if (bad(decode_checked(e->data, size, &truth))) continue;
      r.have_truth = true;
      r.min_tip_retina_distance_mm = truth.min_tip_retina_distance_mm;
      r.min_shaft_lens_clearance_mm = truth.min_shaft_lens_clearance_mm;
      r.tip_entered_trocar = r.tip_entered_trocar || truth.tip_in_trocar;
      r.cleared_fraction = truth.cleared_fraction;
    } else if (channel == channels::kRobotState) {
      if (bad(decode_checked(e->data, size, &state))) continue;
      if (first_utime < 0) first_utime = state.utime;
      last_utime = state.utime;
    } else if (channel == channels::kSupervisorStatus) {
      if (bad(decode_checked(e->data, size, &supervisor))) continue;
      if (supervisor.state != last_state) {
        r.supervisor_changes.push_back({static_cast<double>(supervisor.utime) * 1e-6,
                                        supervisor_state_name(supervisor.state),
                                        supervisor.reason_text});
        last_state = supervisor.state;
      }
      r.final_supervisor_state = supervisor_state_name(supervisor.state);
      r.trajectories_accepted = supervisor.trajectories_accepted;
      r.trajectories_rejected = supervisor.trajectories_rejected;
      r.setpoints_blocked = supervisor.setpoints_blocked;
      supervisor_rejects = rejected_in(supervisor.health);
    } else if (channel == channels::kPlannerStatus) {
      if (bad(decode_checked(e->data, size, &planner))) continue;
      r.planner_complete = planner.complete;
      // The status names the current phase's path: the layers' is the one worth reporting.
      if (planner.phase == vitreo::trajectory_t::PHASE_LAYERS)
        r.path_length_mm = planner.path_length_mm;
      if (planner.phase == vitreo::trajectory_t::PHASE_CLEANUP)
        r.tour_length_mm = planner.path_length_mm;
      r.stretches_skipped = planner.stretches_skipped;
      r.skipped_length_mm = planner.skipped_length_mm;
      r.planner_trajectories_failed = planner.trajectories_failed;
      planner_rejects = rejected_in(planner.health);
    } else if (channel == channels::kCoverage) {
      if (bad(decode_checked(e->data, size, &coverage))) continue;
      r.coverage_total = coverage.total;
      r.coverage_cleared = coverage.cleared;
      r.coverage_unreachable = coverage.unreachable;
    } else if (channel == channels::kMapperStatus) {
      if (bad(decode_checked(e->data, size, &mapper))) continue;
      r.scans_used = mapper.scans_used;
      r.scans_out_of_range = mapper.scans_out_of_range;
      r.scans_censored = mapper.scans_censored;
      r.scans_gated = mapper.scans_gated;
      mapper_rejects = rejected_in(mapper.health);
    } else if (channel == channels::kRobotStatus) {
      if (bad(decode_checked(e->data, size, &robot))) continue;
      robot_rejects = rejected_in(robot.health);
      r.have_robot_status = true;
      r.robot_loop_cycles = robot.health.loop_cycles;
      r.robot_deadline_misses = robot.health.deadline_misses;
      r.robot_jitter_p99_us = robot.health.loop_jitter_p99_us;
      r.robot_missed_periods_run = robot.missed_periods_run;
      r.robot_oct_not_taken = robot.oct_not_taken;
      r.robot_watchdog_holds = robot.watchdog_holds;
    } else if (const ChannelType* type = find_channel_type(channel)) {
      DecodedHeader header;
      bad(type->decode(e->data, size, &header, nullptr));
    } else if (channel != "LCM_SELF_TEST") {
      ++r.undecodable;
    }
  }
  log.expect_events();
  r.log_events = log.events();
  r.log_damage = log.damage();
  if (first_utime >= 0) r.robot_duration_s = static_cast<double>(last_utime - first_utime) * 1e-6;
  r.rejected_inputs = robot_rejects + mapper_rejects + planner_rejects + supervisor_rejects;
  return r;
}

std::string truth_violations(double min_tip_retina_distance_mm, double min_shaft_lens_clearance_mm,
                             bool tip_entered_trocar, double margin_mm) {
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(3);
  const char* separator = "";
  if (!(min_tip_retina_distance_mm >= margin_mm)) {
    out << "the tip sphere came " << min_tip_retina_distance_mm
        << " mm from the true retina, within the margin of " << margin_mm << " mm";
    separator = "; ";
  }
  if (!(min_shaft_lens_clearance_mm > 0.0)) {
    out << separator << "the instrument entered the true lens (clearance "
        << min_shaft_lens_clearance_mm << " mm)";
    separator = "; ";
  }
  if (tip_entered_trocar) out << separator << "the tip went back into the trocar";
  return out.str();
}

std::string log_problems(const RunReport& r, const std::string& path) {
  std::string problems = r.log_damage;
  if (r.undecodable > 0) {
    if (!problems.empty()) problems += "; ";
    problems += path + ": " + std::to_string(r.undecodable) +
                (r.undecodable == 1 ? " message fails" : " messages fail") +
                " the checked decoder (a wrong type on its channel, truncated, or not finite)";
  }
  return problems;
}

std::string format_report(const RunReport& r, double margin_mm) {
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(3);
  out << "robot time            " << r.robot_duration_s << " s\n";
  if (r.have_truth) {
    out << "closest to retina     " << r.min_tip_retina_distance_mm << " mm (true; limit "
        << margin_mm << " mm: " << (r.min_tip_retina_distance_mm >= margin_mm ? "kept" : "VIOLATED")
        << ")\n";
    out << "closest to lens       " << r.min_shaft_lens_clearance_mm
        << " mm (true, shaft: " << (r.min_shaft_lens_clearance_mm > 0.0 ? "kept" : "VIOLATED")
        << ")\n";
    if (r.tip_entered_trocar) out << "trocar                the tip went back into it: VIOLATED\n";
    out << "vitreous cleared      " << 100.0 * r.cleared_fraction
        << " % of the true working volume\n";
  }
  if (r.coverage_total > 0) {
    out << "coverage grid         " << r.coverage_cleared << " of " << r.coverage_total
        << " checkpoints cleared (" << r.coverage_unreachable << " unreachable)\n";
  }
  out << "planned path          layers " << r.path_length_mm << " mm, cleanup tour "
      << r.tour_length_mm << " mm" << (r.planner_complete ? ", complete" : ", not complete") << "; "
      << r.stretches_skipped << (r.stretches_skipped == 1 ? " stretch" : " stretches")
      << " skipped (" << r.skipped_length_mm << " mm); " << r.planner_trajectories_failed
      << (r.planner_trajectories_failed == 1 ? " trajectory" : " trajectories")
      << " failed its own check\n";
  out << "supervisor            "
      << (r.final_supervisor_state.empty() ? "no status" : r.final_supervisor_state)
      << "; trajectories accepted " << r.trajectories_accepted << ", rejected "
      << r.trajectories_rejected << "; setpoints blocked " << r.setpoints_blocked << "\n";
  for (const StateChange& c : r.supervisor_changes) {
    out << "    t=" << c.robot_time_s << " s  " << c.state
        << (c.reason.empty() ? "" : "  (" + c.reason + ")") << "\n";
  }
  out << "A-scans               " << r.scans_used << " used, " << r.scans_out_of_range
      << " out of range (" << r.scans_censored << " of them used as free space), " << r.scans_gated
      << " gated\n";
  if (r.have_robot_status) {
    out.precision(0);
    out << "simulator loop        " << r.robot_deadline_misses << " of " << r.robot_loop_cycles
        << " deadlines missed (p99 lateness " << r.robot_jitter_p99_us << " us), "
        << r.robot_missed_periods_run << " periods run after them, " << r.robot_oct_not_taken
        << " A-scans not taken in them; robot watchdog holds " << r.robot_watchdog_holds << "\n";
    out.precision(3);
  }
  out << "rejected inputs       " << r.rejected_inputs << " (all nodes); undecodable in log "
      << r.undecodable << "\n";
  out << "log                   " << r.log_events << " events"
      << (r.log_damage.empty() ? "" : "; DAMAGED: " + r.log_damage) << "\n";
  return out.str();
}

std::string report_json(const RunReport& r) {
  std::ostringstream out;
  out.precision(9);
  out << "{\"robot_duration_s\": " << r.robot_duration_s
      << ", \"min_tip_retina_distance_mm\": " << r.min_tip_retina_distance_mm
      << ", \"min_shaft_lens_clearance_mm\": " << r.min_shaft_lens_clearance_mm
      << ", \"tip_entered_trocar\": " << (r.tip_entered_trocar ? "true" : "false")
      << ", \"cleared_fraction\": " << r.cleared_fraction << ", \"final_supervisor_state\": \""
      << r.final_supervisor_state
      << "\", \"planner_complete\": " << (r.planner_complete ? "true" : "false")
      << ", \"path_length_mm\": " << r.path_length_mm
      << ", \"tour_length_mm\": " << r.tour_length_mm
      << ", \"stretches_skipped\": " << r.stretches_skipped
      << ", \"skipped_length_mm\": " << r.skipped_length_mm
      << ", \"planner_trajectories_failed\": " << r.planner_trajectories_failed
      << ", \"coverage_total\": " << r.coverage_total
      << ", \"coverage_cleared\": " << r.coverage_cleared
      << ", \"have_robot_status\": " << (r.have_robot_status ? "true" : "false")
      << ", \"robot_loop_cycles\": " << r.robot_loop_cycles
      << ", \"robot_deadline_misses\": " << r.robot_deadline_misses
      << ", \"robot_jitter_p99_us\": " << r.robot_jitter_p99_us
      << ", \"robot_missed_periods_run\": " << r.robot_missed_periods_run
      << ", \"robot_oct_not_taken\": " << r.robot_oct_not_taken
      << ", \"robot_watchdog_holds\": " << r.robot_watchdog_holds
      << ", \"rejected_inputs\": " << r.rejected_inputs << ", \"undecodable\": " << r.undecodable
      << ", \"log_events\": " << r.log_events
      << ", \"log_damaged\": " << (r.log_damage.empty() ? "false" : "true") << "}";
  return out.str();
}

}  // namespace vitreo
