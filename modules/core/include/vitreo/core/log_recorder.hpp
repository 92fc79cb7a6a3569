#pragma once
// Records LCM traffic into a standard LCM log file (readable by lcm-logplayer, lcm-spy and
// every LCM log reader).
//
// Why not lcm-logger: LCM drops a message that arrives while its subscriber's queue is full, and
// lcm-logger (1.3.1) keeps the default queue of 30 with no option to change it. At about 3,000
// messages/s a logger descheduled for 10 ms loses messages the kernel delivered (RcvbufErrors
// stays 0), and the log then shows sequence gaps the system never had. This recorder sizes its
// queue deliberately and counts what it could not write.

#include <lcm/eventlog.h>
#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <map>
#include <string>

namespace vitreo {

/// "" if LCM takes `expression` as a channel expression (GRegex, anchored at both ends), else
/// GRegex's reason. For command lines, before anything is created.
std::string channel_regex_problem(const std::string& expression);

struct LogRecorderOptions {
  std::string channel_regex = ".*";  // LCM's channel regular expression (implicitly anchored)
  int queue_capacity = 1 << 16;      // messages held while the writer is descheduled (~20 s)
};

class LogRecorder {
 public:
  /// Subscribes, then creates (truncates) the log at path: once the file exists, the recorder
  /// takes every message (scripts wait for it). Throws std::runtime_error naming the
  /// path when it cannot be created, or the regex when LCM refuses it.
  LogRecorder(lcm::LCM& lcm, const std::string& path, LogRecorderOptions options = {});
  LogRecorder(const LogRecorder&) = delete;
  LogRecorder& operator=(const LogRecorder&) = delete;
  ~LogRecorder();

  /// Messages handed to the log file (buffered: on disk once a flush has succeeded; the
  /// recorder flushes every 4096 messages itself).
  int64_t recorded() const { return recorded_; }
  /// A write or flush failed (disk full, I/O error): nothing more is written, and messages
  /// that arrive afterwards are counted as lost. error() says what failed.
  bool failed() const { return !first_error_.empty(); }
  const std::string& error() const { return first_error_; }
  int64_t lost_after_failure() const { return lost_after_failure_; }
  const std::map<std::string, int64_t>& per_channel() const { return per_channel_; }
  const std::string& path() const { return path_; }

  /// Flushes the log to the operating system; false once anything has failed.
  bool flush();

 private:
  static void on_message(const lcm_recv_buf_t* buffer, const char* channel, void* self);
  void record(const lcm_recv_buf_t& buffer, const char* channel);
  void fail(const char* what);
  static constexpr int64_t kFlushEvery = 4096;  // messages between flushes

  lcm::LCM& lcm_;
  std::string path_;
  lcm_eventlog_t* log_ = nullptr;
  lcm_subscription_t* subscription_ = nullptr;
  int64_t recorded_ = 0;
  int64_t lost_after_failure_ = 0;
  std::string first_error_;
  std::map<std::string, int64_t> per_channel_;
};

}  // namespace vitreo
