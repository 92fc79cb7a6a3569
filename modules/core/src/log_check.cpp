#include "vitreo/core/log_check.hpp"

#include <lcm/lcm-cpp.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>

#include "vitreo/core/channel_registry.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/log_reader.hpp"

namespace vitreo {

std::string LogCheckOptions::check() const {
  std::ostringstream out;
  if (!(std::isfinite(speed_factor) && speed_factor > 0.0)) {
    out << "speed_factor must be a finite number > 0, got " << speed_factor;
  } else if (!(rate_tolerance >= 0.0 && rate_tolerance < 1.0)) {
    out << "rate_tolerance must be in [0, 1), got " << rate_tolerance;
  } else if (!(std::isfinite(skip_start_s) && skip_start_s >= 0.0)) {
    out << "skip_start_s must be a finite number >= 0, got " << skip_start_s;
  } else if (!(std::isfinite(skip_end_s) && skip_end_s >= 0.0)) {
    out << "skip_end_s must be a finite number >= 0, got " << skip_end_s;
  } else if (const std::string problem = not_recorded_problem(not_recorded); !problem.empty()) {
    out << "not_recorded: " << problem;
  }
  return out.str();
}

std::string not_recorded_problem(const std::set<std::string>& channels) {
  // The periodic channels alone: any other is not expected anyway.
  const std::map<std::string, double> periodic = expected_rates_hz(SystemConfig{});
  for (const std::string& channel : channels) {
    if (periodic.count(channel)) continue;
    std::ostringstream out;
    out << "'" << channel << "' is not one of the periodic channels (";
    for (auto it = periodic.begin(); it != periodic.end(); ++it)
      out << (it == periodic.begin() ? "" : ", ") << it->first;
    out << ")";
    return out.str();
  }
  return "";
}

std::map<std::string, double> expected_rates_hz(const SystemConfig& c) {
  return {
      {channels::kRobotState, c.robot_sim.control_rate_hz},
      {channels::kSimTruth, c.robot_sim.control_rate_hz},
      {channels::kRobotCommand, c.robot_sim.control_rate_hz},
      {channels::kOctScan, c.robot_sim.oct_rate_hz},
      {channels::kRobotStatus, c.robot_sim.status_rate_hz},
      {channels::kRetinaModel, c.mapper.publish_rate_hz},
      {channels::kMapperStatus, c.mapper.publish_rate_hz},
      {channels::kPlannerStatus, c.planner.status_rate_hz},
      {channels::kSupervisorStatus, c.supervisor.status_rate_hz},
  };
}

std::map<std::string, double> slowest_rates_hz(const SystemConfig& c) {
  return {{channels::kRetinaModel, c.mapper.unchanged_model_rate_hz}};
}

std::vector<ChannelLogStats> analyse_log(const std::string& path, const SystemConfig& config,
                                         const LogCheckOptions& options, std::string* damage) {
  if (const std::string error = options.check(); !error.empty()) {
    throw std::invalid_argument("log check options: " + error);
  }
  LogReader log(path);
  struct Entry {
    ChannelLogStats stats;
    bool has_seq = false;
    int64_t last_seq = 0;
    std::vector<int64_t> timestamps;
    std::vector<int64_t> missing;  // the seqs of short gaps (long ones only counted)
  };
  // A gap this long is not a dropout burst: its seqs are not listed, only counted.
  constexpr int64_t kListedGapMax = 10000;
  std::map<std::string, Entry> entries;
  std::set<int64_t> lost_scans;  // OCT_SCAN seqs SIM_TRUTH reports as lost in a dropout
  int64_t first_us = -1, last_us = -1;
  for (const lcm::LogEvent* event = log.next(); event; event = log.next()) {
    // LCM's own UDP self-test message is not ours.
    if (std::string(event->channel) == "LCM_SELF_TEST") continue;
    if (first_us < 0) first_us = event->timestamp;
    last_us = event->timestamp;
    Entry& entry = entries[event->channel];
    entry.stats.channel = event->channel;
    ++entry.stats.messages;
    entry.timestamps.push_back(event->timestamp);
    const ChannelType* type = find_channel_type(event->channel);
    DecodedHeader header;
    const char* field = "";
    const Reason reason =
        type ? type->decode(event->data, static_cast<size_t>(event->datalen), &header, &field)
             : Reason::kFingerprint;
    if (reason != Reason::kNone) {
      if (entry.stats.decode_failures++ == 0) {
        entry.stats.first_failure =
            type ? std::string(lcm_checks::reason_name(reason)) + " at " + field
                 : std::string("unknown channel");
      }
      continue;
    }
    if (entry.has_seq) {
      if (header.seq <= entry.last_seq) {
        ++entry.stats.out_of_order;
      } else {
        // In unsigned arithmetic: seqs 2^63 apart (a damaged or forged field) overflowed the
        // signed difference, and the short-gap listing below then ran on until memory ran out.
        const uint64_t gap =
            static_cast<uint64_t>(header.seq) - static_cast<uint64_t>(entry.last_seq) - 1;
        const auto room =
            static_cast<uint64_t>(std::numeric_limits<int64_t>::max() - entry.stats.sequence_gaps);
        entry.stats.sequence_gaps += static_cast<int64_t>(std::min(gap, room));
        if (gap <= static_cast<uint64_t>(kListedGapMax)) {
          for (int64_t s = entry.last_seq + 1; s < header.seq; ++s) entry.missing.push_back(s);
        }
      }
    }
    entry.has_seq = true;
    entry.last_seq = header.seq;
    if (event->channel == std::string(channels::kSimTruth)) {
      vitreo::sim_truth_t truth{};
      if (decode_checked(event->data, static_cast<size_t>(event->datalen), &truth) ==
              Reason::kNone &&
          truth.scan_seq >= 0 && !truth.scan_delivered) {
        lost_scans.insert(truth.scan_seq);
      }
    }
  }
  log.expect_events();
  if (damage != nullptr) *damage = log.damage();
  if (auto it = entries.find(channels::kOctScan); it != entries.end()) {
    ChannelLogStats& oct = it->second.stats;
    for (int64_t seq : it->second.missing) oct.sensor_dropouts += lost_scans.count(seq);
    oct.sequence_gaps -= oct.sensor_dropouts;
  }
  const std::map<std::string, double> expected = expected_rates_hz(config);
  const std::map<std::string, double> slowest = slowest_rates_hz(config);
  const double window_start = static_cast<double>(first_us) * 1e-6 + options.skip_start_s;
  const double window_end = static_cast<double>(last_us) * 1e-6 - options.skip_end_s;
  std::vector<ChannelLogStats> result;
  for (const auto& [channel, rate] : expected) {
    if (!entries.count(channel) && !options.not_recorded.count(channel)) {
      ChannelLogStats missing;
      missing.channel = channel;
      missing.expected_rate_hz = rate * options.speed_factor;
      missing.rate_measured = window_end > window_start;
      result.push_back(missing);
    }
  }
  for (auto& [channel, entry] : entries) {
    auto it = expected.find(channel);
    if (it != expected.end()) {
      entry.stats.expected_rate_hz = it->second * options.speed_factor;
      auto floor = slowest.find(channel);
      if (floor != slowest.end())
        entry.stats.slowest_rate_hz = floor->second * options.speed_factor;
    }
    // Intervals over their span, not messages over the window: a count in a fixed window is
    // off by up to one message, 7 % of a 4 Hz channel in a few seconds' log.
    int64_t in_window = 0;
    double first_s = 0.0, last_s = 0.0;
    for (int64_t t : entry.timestamps) {
      const double ts = static_cast<double>(t) * 1e-6;
      if (ts < window_start || ts > window_end) continue;
      if (in_window++ == 0) first_s = ts;
      last_s = ts;
    }
    if (in_window >= 2 && last_s > first_s) {
      entry.stats.rate_hz = static_cast<double>(in_window - 1) / (last_s - first_s);
    }
    entry.stats.rate_measured = window_end > window_start;
    result.push_back(entry.stats);
  }
  return result;
}

std::vector<std::string> log_problems(const std::vector<ChannelLogStats>& stats,
                                      const LogCheckOptions& options) {
  if (const std::string error = options.check(); !error.empty()) {
    throw std::invalid_argument("log check options: " + error);
  }
  std::vector<std::string> problems;
  // Every channel at "0 Hz" said nothing of why: no span was left to measure rates over.
  const bool rates_measured = std::all_of(stats.begin(), stats.end(),
                                          [](const ChannelLogStats& s) { return s.rate_measured; });
  if (!rates_measured) {
    std::ostringstream p;
    p << "the log is no longer than the " << options.skip_start_s + options.skip_end_s
      << " s its start and end skips leave out: no span to measure rates over";
    problems.push_back(p.str());
  }
  for (const ChannelLogStats& s : stats) {
    std::ostringstream p;
    if (s.messages == 0) {
      p << s.channel << ": no messages";
    } else if (s.decode_failures > 0) {
      p << s.channel << ": " << s.decode_failures << " messages do not decode (" << s.first_failure
        << ")";
    } else if (s.out_of_order > 0) {
      p << s.channel << ": " << s.out_of_order << " messages out of order";
    } else if (s.sequence_gaps > 0) {
      p << s.channel << ": " << s.sequence_gaps << " messages missing (sequence gaps)";
    } else if (s.expected_rate_hz > 0.0 && rates_measured) {
      const double floor = s.slowest_rate_hz > 0.0 ? s.slowest_rate_hz : s.expected_rate_hz;
      const bool varies = floor < s.expected_rate_hz;
      if (s.rate_hz < floor * (1.0 - options.rate_tolerance) ||
          s.rate_hz > s.expected_rate_hz * (1.0 + options.rate_tolerance)) {
        p << s.channel << ": " << s.rate_hz << " Hz, expected ";
        if (varies) p << "between " << floor << " and ";
        p << s.expected_rate_hz << " Hz +- " << 100.0 * options.rate_tolerance << " %";
      }
    }
    if (!p.str().empty()) problems.push_back(p.str());
  }
  return problems;
}

}  // namespace vitreo
