#pragma once
// Fixed-rate loops and their timing statistics.
//
// RateLoop paces a loop on absolute steady_clock deadlines (never the wall-clock time of day):
// a late cycle is counted, and cycles that were missed entirely are skipped rather than run in
// a burst. LoopTiming records the lateness of each cycle in a fixed histogram, so recording is
// real-time safe (no allocation, no lock).

#include <array>
#include <chrono>
#include <cstdint>

#include "vitreo/node_health_t.hpp"

namespace vitreo {

/// Lateness statistics of a fixed-rate loop. record() is real-time safe.
class LoopTiming {
 public:
  explicit LoopTiming(double period_us) : period_us_(period_us) {}

  /// Records one cycle that started lateness_us after its deadline (>= 0), or missed it.
  void record(double lateness_us, bool missed_deadline);
  void add_missed(int64_t cycles) { misses_ += cycles; }

  int64_t cycles() const { return cycles_; }
  int64_t deadline_misses() const { return misses_; }
  double period_us() const { return period_us_; }
  double max_lateness_us() const { return max_us_; }
  /// Upper edge of the histogram bin holding the q-quantile of lateness (q in (0, 1]).
  double quantile_us(double q) const;

  /// Fills the loop part of a node_health_t.
  void fill(vitreo::node_health_t* health) const;

 private:
  static constexpr int kBins = 2000;  // 10 us bins up to 20 ms, then one overflow bin
  static constexpr double kBinUs = 10.0;
  double period_us_;
  int64_t cycles_ = 0;
  int64_t misses_ = 0;
  double max_us_ = 0.0;
  std::array<int64_t, kBins + 1> histogram_{};
};

/// The speeds a simulated robot may run at (robot time per wall time), and so the rates at which
/// a node that extrapolates robot time between states may see it run.
inline constexpr double kMinSpeedFactor = 0.01;
inline constexpr double kMaxSpeedFactor = 100.0;

/// Paces a loop in real time at rate_hz (times speed_factor), on absolute deadlines.
class RateLoop {
 public:
  using Clock = std::chrono::steady_clock;
  /// speed_factor > 1 runs faster than real time: the period on the clock is period / factor.
  RateLoop(double rate_hz, double speed_factor = 1.0);

  /// Sleeps until the next deadline. Returns the number of whole periods that were missed and
  /// skipped (0 normally). Records lateness in timing().
  int64_t wait_next();

  const LoopTiming& timing() const { return timing_; }

 private:
  Clock::duration period_;
  Clock::time_point next_;
  bool started_ = false;
  LoopTiming timing_;
};

}  // namespace vitreo
