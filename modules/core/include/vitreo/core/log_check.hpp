#pragma once
// Checks a recorded LCM log: every message decodes through the checked decoder, sequence
// numbers have no gaps, and periodic channels arrive at their configured rates. OCT scans the
// simulator reports as lost in a sensor dropout (SIM_TRUTH) are not transport gaps.

#include <map>
#include <set>
#include <string>
#include <vector>

#include "vitreo/core/system_config.hpp"

namespace vitreo {

struct ChannelLogStats {
  std::string channel;
  int64_t messages = 0;
  int64_t decode_failures = 0;    // includes unknown channels
  int64_t sequence_gaps = 0;      // messages missing between consecutive ones
  int64_t sensor_dropouts = 0;    // OCT_SCAN seqs the simulator reports lost by the sensor
  int64_t out_of_order = 0;       // sequence number not above the previous one
  double rate_hz = 0.0;           // intervals in the log less its skipped ends (wall time)
  bool rate_measured = true;      // false: the skipped ends leave no span of the log
  double expected_rate_hz = 0.0;  // 0: event driven, no rate to check
  double slowest_rate_hz = 0.0;   // a channel sent faster when there is news: its floor (0: none)
  std::string first_failure;
};

struct LogCheckOptions {
  double skip_start_s = 1.0;  // ignore start-up
  double skip_end_s = 0.5;    // and shut-down when measuring rates
  double rate_tolerance = 0.10;
  double speed_factor = 1.0;  // robot time per wall time of the run that was recorded
  /// Channels the recording left out on purpose (scripts/vitrectomy leaves out RETINA_MODEL):
  /// none of their messages is expected. Each must be one of expected_rates_hz's.
  std::set<std::string> not_recorded;

  /// "" if the options are usable, else what is wrong, naming the field: finite speed_factor
  /// > 0, 0 <= rate_tolerance < 1, finite skip_start_s and skip_end_s >= 0 (a 0 or NaN factor
  /// or a NaN tolerance would switch the rate check off), not_recorded only channels whose rate
  /// the configuration promises.
  std::string check() const;
};

/// "" if every one of `channels` is a periodic channel (one of expected_rates_hz's), else which
/// is not, listing those that are.
std::string not_recorded_problem(const std::set<std::string>& channels);

/// Rates the configuration promises for each periodic channel (robot time).
std::map<std::string, double> expected_rates_hz(const SystemConfig& config);
/// For the channels sent at a lower rate when nothing changes (RETINA_MODEL): that rate.
std::map<std::string, double> slowest_rates_hz(const SystemConfig& config);

/// Reads the log. Throws std::runtime_error if it cannot be read or holds no event,
/// std::invalid_argument if options.check() finds a problem. `damage`, if given, is set to the
/// log's damage ("" if intact; LogReader::damage): the events after a damaged one may be lost.
std::vector<ChannelLogStats> analyse_log(const std::string& path, const SystemConfig& config,
                                         const LogCheckOptions& options,
                                         std::string* damage = nullptr);

/// Problems in the stats (empty if none): a missing periodic channel, a rate out of
/// tolerance (or, once, a log too short to measure rates over), a gap, a reordering, a decode
/// failure. Throws std::invalid_argument if
/// options.check() finds a problem.
std::vector<std::string> log_problems(const std::vector<ChannelLogStats>& stats,
                                      const LogCheckOptions& options);

}  // namespace vitreo
