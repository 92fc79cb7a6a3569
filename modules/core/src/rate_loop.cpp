#include "vitreo/core/rate_loop.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

namespace vitreo {

void LoopTiming::record(double lateness_us, bool missed_deadline) {
  ++cycles_;
  if (missed_deadline) ++misses_;
  lateness_us = std::max(0.0, lateness_us);
  max_us_ = std::max(max_us_, lateness_us);
  const int bin = std::min(kBins, static_cast<int>(lateness_us / kBinUs));
  ++histogram_[static_cast<size_t>(bin)];
}

double LoopTiming::quantile_us(double q) const {
  if (cycles_ == 0) return 0.0;
  const auto needed = static_cast<int64_t>(std::ceil(q * static_cast<double>(cycles_)));
  int64_t seen = 0;
  for (int bin = 0; bin <= kBins; ++bin) {
    seen += histogram_[static_cast<size_t>(bin)];
    if (seen >= needed) return bin == kBins ? max_us_ : (bin + 1) * kBinUs;
  }
  return max_us_;
}

void LoopTiming::fill(vitreo::node_health_t* health) const {
  health->loop_cycles = cycles_;
  health->deadline_misses = misses_;
  health->loop_period_us = period_us_;
  health->loop_jitter_p99_us = quantile_us(0.99);
  health->loop_jitter_max_us = max_us_;
}

RateLoop::RateLoop(double rate_hz, double speed_factor)
    : timing_(1e6 / (rate_hz > 0 ? rate_hz : 1.0)) {
  // A period beyond a second would also outlast a shutdown request in its sleep.
  const double period_s = 1.0 / (rate_hz * speed_factor);
  if (!(rate_hz > 0.0) || !(speed_factor > 0.0) || !(period_s >= 1e-6 && period_s <= 1.0)) {
    throw std::invalid_argument(
        "RateLoop: rate x speed factor must give a period between 1 us and 1 s");
  }
  period_ = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(1.0 / (rate_hz * speed_factor)));
}

int64_t RateLoop::wait_next() {
  if (!started_) {
    started_ = true;
    next_ = Clock::now() + period_;
    timing_.record(0.0, false);
    return 0;
  }
  std::this_thread::sleep_until(next_);
  const Clock::time_point now = Clock::now();
  const double lateness_us = std::chrono::duration<double, std::micro>(now - next_).count();
  // A cycle that starts a whole period late has missed its deadline; skip the periods it lost
  // instead of running them back to back.
  int64_t skipped = 0;
  if (now - next_ >= period_) skipped = (now - next_) / period_;
  timing_.record(lateness_us, skipped > 0);
  if (skipped > 0) timing_.add_missed(skipped - 1);
  next_ += period_ * (skipped + 1);
  return skipped;
}

}  // namespace vitreo
