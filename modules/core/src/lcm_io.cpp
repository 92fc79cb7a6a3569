#include "vitreo/core/lcm_io.hpp"

#include <algorithm>
#include <cstdio>

namespace vitreo {

namespace lcm_checks {
const char* reason_name(Reason reason) {
  switch (reason) {
    case Reason::kNone:
      return "none";
    case Reason::kMalformed:
      return "malformed";
    case Reason::kFingerprint:
      return "wrong fingerprint";
    case Reason::kNonFinite:
      return "non-finite value";
    case Reason::kOutOfOrder:
      return "out of order";
    case Reason::kInvalid:
      return "invalid value";
    case Reason::kAuth:
      return "authentication failed";
    case Reason::kStale:
      return "stale";
  }
  return "unknown";
}
}  // namespace lcm_checks

void InputHealth::reject(Reason reason, const std::string& channel, const char* detail) {
  ++rejected_[static_cast<size_t>(reason)];
  char text[kLastRejectCapacity + 1];
  const bool with_detail = detail != nullptr && detail[0] != '\0';
  const int n =
      std::snprintf(text, sizeof(text), with_detail ? "%s: %s (%s)" : "%s: %s", channel.c_str(),
                    lcm_checks::reason_name(reason), with_detail ? detail : "");
  last_reject_.assign(text, std::min(static_cast<size_t>(std::max(n, 0)), kLastRejectCapacity));
}

int64_t InputHealth::rejected_total() const {
  int64_t total = 0;
  for (size_t i = 1; i < rejected_.size(); ++i) total += rejected_[i];
  return total;
}

void InputHealth::fill(vitreo::node_health_t* health) const {
  health->accepted = accepted_;
  health->rejected_malformed = rejected(Reason::kMalformed);
  health->rejected_fingerprint = rejected(Reason::kFingerprint);
  health->rejected_nonfinite = rejected(Reason::kNonFinite);
  health->rejected_out_of_order = rejected(Reason::kOutOfOrder);
  health->rejected_invalid = rejected(Reason::kInvalid);
  health->rejected_auth = rejected(Reason::kAuth);
  health->rejected_stale = rejected(Reason::kStale);
  health->sequence_gaps = sequence_gaps_;
  health->sequence_resyncs = sequence_resyncs_;
  health->last_reject = last_reject_;
}

NodeIo::~NodeIo() {
  for (auto& input : inputs_) {
    if (input->subscription) lcm_->unsubscribe(input->subscription);
  }
}

}  // namespace vitreo
