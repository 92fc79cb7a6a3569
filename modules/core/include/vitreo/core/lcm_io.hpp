#pragma once
// Checked LCM input and allocation-free output for every node.
//
// LCM's generated decoders are unsafe on hostile input and its typed subscriptions drop bad
// messages silently (docs/reliability.md). Every node therefore subscribes to raw bytes and
// decodes through decode_checked(), which validates the fingerprint, every length field and
// every float before the generated decoder runs, and never throws. Rejects are counted by
// reason in InputHealth and published in the node's status.

#include <lcm/lcm-cpp.hpp>

#include <array>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "vitreo/core/lcm_checks.hpp"
#include "vitreo/node_health_t.hpp"

namespace vitreo {

using lcm_checks::Reason;

/// Decodes an encoded message of type T into *out after validating all of it.
/// Returns Reason::kNone on success; on failure *out is unspecified and *field (if given)
/// names the offending field. Never throws.
template <typename T>
Reason decode_checked(const void* data, size_t size, T* out, const char** field = nullptr) {
  const auto* bytes = static_cast<const uint8_t*>(data);
  lcm_checks::Reader reader(bytes, size);
  int64_t hash = 0;
  if (!reader.integer_int64_t(&hash)) {
    if (field) *field = "fingerprint";
    return Reason::kMalformed;
  }
  if (hash != T::getHash()) {
    if (field) *field = "fingerprint";
    return Reason::kFingerprint;
  }
  Reason reason = lcm_checks::check_body(reader, static_cast<const T*>(nullptr));
  if (reason == Reason::kNone && reader.remaining() != 0) {
    reader.fail(Reason::kMalformed, "trailing bytes");
    reason = Reason::kMalformed;
  }
  if (reason != Reason::kNone) {
    if (field) *field = reader.failed_field();
    return reason;
  }
  try {
    if (out->decode(data, 0, static_cast<int>(size)) != static_cast<int>(size)) {
      if (field) *field = "decode";
      return Reason::kMalformed;
    }
  } catch (...) {
    if (field) *field = "decode";
    return Reason::kMalformed;
  }
  return Reason::kNone;
}

/// Counts accepted and rejected input messages of one node, by reason.
class InputHealth {
 public:
  InputHealth() { last_reject_.reserve(kLastRejectCapacity); }
  void accept() { ++accepted_; }
  /// Counts a rejection and keeps "CHANNEL: reason (detail)", truncated to the reserved
  /// capacity: rejecting does not allocate (a real-time loop may meet bad input).
  void reject(Reason reason, const std::string& channel, const char* detail);
  void add_gap(int64_t missing) {  // saturating: a forged jump must not wrap the count
    sequence_gaps_ = missing > INT64_MAX - sequence_gaps_ ? INT64_MAX : sequence_gaps_ + missing;
  }
  void add_resync() { ++sequence_resyncs_; }
  int64_t accepted() const { return accepted_; }
  int64_t rejected(Reason reason) const { return rejected_[static_cast<size_t>(reason)]; }
  int64_t rejected_total() const;
  int64_t sequence_gaps() const { return sequence_gaps_; }
  int64_t sequence_resyncs() const { return sequence_resyncs_; }
  const std::string& last_reject() const { return last_reject_; }

  /// Fills the input part of a node_health_t (loop statistics are left untouched).
  void fill(vitreo::node_health_t* health) const;

 private:
  int64_t accepted_ = 0;
  std::array<int64_t, lcm_checks::kReasonCount> rejected_{};
  int64_t sequence_gaps_ = 0;
  int64_t sequence_resyncs_ = 0;
  static constexpr size_t kLastRejectCapacity = 255;
  std::string last_reject_;
};

/// Admits only strictly increasing sequence numbers; counts what went missing in between.
class SequenceGate {
 public:
  /// True if seq is newer than the last admitted one. *missing gets the size of the gap.
  bool admit(int64_t seq, int64_t* missing) {
    *missing = 0;
    if (has_last_ && seq <= last_) return false;
    // In unsigned arithmetic: seq > last_, so the difference fits, where the signed one of
    // extreme numbers (INT64_MIN, then INT64_MAX) would overflow.
    if (has_last_) {
      const uint64_t gap = static_cast<uint64_t>(seq) - static_cast<uint64_t>(last_) - 1;
      *missing = gap > static_cast<uint64_t>(INT64_MAX) ? INT64_MAX : static_cast<int64_t>(gap);
    }
    last_ = seq;
    has_last_ = true;
    return true;
  }
  bool has_last() const { return has_last_; }
  int64_t last() const { return last_; }
  void reset() { has_last_ = false; }

 private:
  bool has_last_ = false;
  int64_t last_ = 0;
};

/// Out-of-order messages in a row, each numbered above the one before, after which an
/// unauthenticated stream is taken back (SubscribeOptions::resync_after).
inline constexpr int kResyncAfter = 3;

/// Options of one input subscription.
struct SubscribeOptions {
  int queue_capacity = 100;    // LCM drops the newest message when the queue is full
  bool check_sequence = true;  // reject seq <= last accepted (messages must have `seq`)
  // With check_sequence: after this many out-of-order messages in a row, each numbered above
  // the one before, the stream is taken to number from below now (its publisher restarted, or
  // one message carried an absurd number that locked the stream out) and the gate starts again
  // at the last of them, which goes on to the handler. 0: never. Never on an authenticated
  // channel: there a replayed run of genuine messages would pass.
  int resync_after = 0;
};

/// A node's LCM endpoint: checked typed subscriptions and preallocated publishers.
/// Handlers run inside lcm.handle(); nothing thrown by a handler escapes into LCM.
class NodeIo {
 public:
  // Room for any status or command from the start: a status's texts (up to 255 characters each)
  // first grew the buffer on a fixed-rate loop's rejection branch (a forged command's ESTOP).
  explicit NodeIo(lcm::LCM* lcm) : lcm_(lcm) { buffer_.reserve(kReservedPublishBytes); }
  NodeIo(const NodeIo&) = delete;
  NodeIo& operator=(const NodeIo&) = delete;
  ~NodeIo();

  /// Subscribes to channel with a checked decoder for T. The handler receives the decoded
  /// message and returns Reason::kNone to accept it or a reason to reject it (e.g. kInvalid
  /// after a range check, kStale). The decoded message object is reused between calls.
  template <typename T>
  void subscribe(const std::string& channel, std::function<Reason(const T&)> handler,
                 SubscribeOptions options = {}) {
    auto input = std::make_unique<TypedInput<T>>(this, channel, std::move(handler), options);
    input->subscription =
        lcm_->subscribe(channel, &InputBase::on_raw, static_cast<InputBase*>(input.get()));
    if (input->subscription) input->subscription->setQueueCapacity(options.queue_capacity);
    inputs_.push_back(std::move(input));
  }

  /// Encodes msg into a buffer kept between calls (it only grows) and publishes it. Takes the
  /// channel as a C string and publishes through LCM's C API, because the C++ API's
  /// std::string parameter allocates for names longer than the small-string buffer: this is
  /// real-time safe once the buffer has grown to the message's size.
  template <typename T>
  void publish(const char* channel, const T& msg) {
    const int size = msg.getEncodedSize();
    if (static_cast<int>(buffer_.size()) < size) buffer_.resize(static_cast<size_t>(size));
    msg.encode(buffer_.data(), 0, size);
    lcm_publish(lcm_->getUnderlyingLCM(), channel, buffer_.data(), static_cast<unsigned int>(size));
  }
  template <typename T>
  void publish(const std::string& channel, const T& msg) {
    publish(channel.c_str(), msg);
  }

  InputHealth& health() { return health_; }
  const InputHealth& health() const { return health_; }
  /// Called by a handler before it returns a rejection: what was wrong, for the health's last
  /// rejection (without it, "rejected by its handler"). The text must outlive the handler's
  /// return: a literal, or a string the node keeps.
  void reject_because(const char* text) { reject_detail_ = text; }
  lcm::LCM& lcm() { return *lcm_; }

 private:
  struct InputBase {
    InputBase(NodeIo* io, std::string channel, SubscribeOptions options)
        : io(io), channel(std::move(channel)), options(options) {}
    virtual ~InputBase() = default;
    void on_raw(const lcm::ReceiveBuffer* buffer, const std::string& /*channel*/) {
      try {
        deliver(buffer->data, buffer->data_size);
      } catch (const std::exception& error) {
        char what[160];
        std::snprintf(what, sizeof(what), "handler threw: %s", error.what());
        io->health_.reject(Reason::kInvalid, channel, what);
      } catch (...) {
        io->health_.reject(Reason::kInvalid, channel, "handler threw");
      }
    }
    virtual void deliver(const void* data, uint32_t size) = 0;
    // An out-of-order seq: counts the run of them that number upwards; true once it reaches
    // resync_after (the gate has then started again).
    bool resynchronized(int64_t seq) {
      if (options.resync_after <= 0) return false;
      run_below_ = run_below_ > 0 && seq > run_last_ ? run_below_ + 1 : 1;
      run_last_ = seq;
      if (run_below_ < options.resync_after) return false;
      run_below_ = 0;
      sequence.reset();
      io->health_.add_resync();
      return true;
    }
    NodeIo* io;
    std::string channel;
    SubscribeOptions options;
    SequenceGate sequence;
    int run_below_ = 0;     // out-of-order messages in a row, each numbered above the last
    int64_t run_last_ = 0;  // seq of the newest of them
    lcm::Subscription* subscription = nullptr;
  };

  template <typename T>
  struct TypedInput final : InputBase {
    TypedInput(NodeIo* io, std::string channel, std::function<Reason(const T&)> handler,
               SubscribeOptions options)
        : InputBase(io, std::move(channel), options), handler(std::move(handler)) {}
    void deliver(const void* data, uint32_t size) override {
      const char* field = "";
      Reason reason = decode_checked(data, size, &message, &field);
      if (reason != Reason::kNone) {
        io->health_.reject(reason, channel, field);
        return;
      }
      if (options.check_sequence) {
        if (sequence.has_last() && message.seq <= sequence.last()) {
          if (!resynchronized(message.seq)) {
            char what[64];
            std::snprintf(what, sizeof(what), "seq %lld not above %lld",
                          static_cast<long long>(message.seq),
                          static_cast<long long>(sequence.last()));
            io->health_.reject(Reason::kOutOfOrder, channel, what);
            return;
          }
        } else {
          run_below_ = 0;
        }
      }
      io->reject_detail_ = nullptr;
      reason = handler(message);
      if (reason != Reason::kNone) {
        io->health_.reject(reason, channel,
                           io->reject_detail_ ? io->reject_detail_ : "rejected by its handler");
        return;
      }
      if (options.check_sequence) {
        int64_t missing = 0;
        sequence.admit(message.seq, &missing);
        io->health_.add_gap(missing);
      }
      io->health_.accept();
    }
    std::function<Reason(const T&)> handler;
    T message;
  };

  lcm::LCM* lcm_;
  InputHealth health_;
  const char* reject_detail_ = nullptr;
  std::vector<std::unique_ptr<InputBase>> inputs_;
  static constexpr size_t kReservedPublishBytes = 8192;
  std::vector<uint8_t> buffer_;
};

}  // namespace vitreo
