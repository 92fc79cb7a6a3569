#include "vitreo/core/log_recorder.hpp"

#include <fcntl.h>
#include <glib.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace vitreo {

std::string channel_regex_problem(const std::string& expression) {
  GError* regex_error = nullptr;
  GRegex* regex = g_regex_new(("^" + expression + "$").c_str(), static_cast<GRegexCompileFlags>(0),
                              static_cast<GRegexMatchFlags>(0), &regex_error);
  if (regex != nullptr) {
    g_regex_unref(regex);
    return "";
  }
  const std::string why = regex_error != nullptr ? regex_error->message : "unknown error";
  if (regex_error != nullptr) g_error_free(regex_error);
  return why;
}

LogRecorder::LogRecorder(lcm::LCM& lcm, const std::string& path, LogRecorderOptions options)
    : lcm_(lcm), path_(path) {
  if (options.queue_capacity < 1) {
    throw std::runtime_error("log recorder: queue capacity must be at least 1 message, got " +
                             std::to_string(options.queue_capacity));
  }
  // The expression is compiled here first as LCM compiles it: LCM leaks a copy of an expression
  // it refuses, and says why only on stderr.
  if (const std::string why = channel_regex_problem(options.channel_regex); !why.empty()) {
    throw std::runtime_error("LCM refused the channel expression '" + options.channel_regex +
                             "': " + why);
  }
  // Subscribed before the file is created, so that a refused expression leaves an existing log
  // untouched. Nothing is dispatched meanwhile: LCM calls on_message only inside a handle call
  // on this thread.
  subscription_ = lcm_subscribe(lcm_.getUnderlyingLCM(), options.channel_regex.c_str(),
                                &LogRecorder::on_message, this);
  if (subscription_ == nullptr) {
    throw std::runtime_error("LCM refused the channel expression '" + options.channel_regex + "'");
  }
  lcm_subscription_set_queue_capacity(subscription_, options.queue_capacity);
  errno = 0;
  log_ = lcm_eventlog_create(path.c_str(), "w");
  if (log_ == nullptr) {
    const int error = errno;
    lcm_unsubscribe(lcm_.getUnderlyingLCM(), subscription_);
    throw std::runtime_error("cannot create the log file '" + path +
                             "': " + (error != 0 ? std::strerror(error) : "unknown error"));
  }
}

LogRecorder::~LogRecorder() {
  lcm_unsubscribe(lcm_.getUnderlyingLCM(), subscription_);
  lcm_eventlog_destroy(log_);
}

void LogRecorder::on_message(const lcm_recv_buf_t* buffer, const char* channel, void* self) {
  static_cast<LogRecorder*>(self)->record(*buffer, channel);
}

void LogRecorder::record(const lcm_recv_buf_t& buffer, const char* channel) {
  if (failed()) {
    ++lost_after_failure_;
    return;
  }
  lcm_eventlog_event_t event{};
  event.timestamp = buffer.recv_utime;
  event.channellen = static_cast<int32_t>(std::strlen(channel));
  event.datalen = static_cast<int32_t>(buffer.data_size);
  event.channel = const_cast<char*>(channel);  // the C API takes non-const but only reads
  event.data = buffer.data;
  errno = 0;
  if (lcm_eventlog_write_event(log_, &event) != 0 || std::ferror(log_->f)) {
    fail("writing");
    ++lost_after_failure_;
    return;
  }
  ++recorded_;
  ++per_channel_[channel];
  // Flushed every few thousand messages, so that a full disk is found while recording (and
  // the recording stops) rather than at the end.
  if (recorded_ % kFlushEvery == 0) flush();
}

bool LogRecorder::flush() {
  if (failed()) return false;
  errno = 0;
  if (std::fflush(log_->f) != 0) {
    fail("flushing");
    return false;
  }
  // Start writing the flushed pages to disk now, without waiting for them. Left to the kernel,
  // a file written without pause is written back about every 30 s (its pages' expiry), all
  // of it at once: over UDP at x2 that was some 37 MB, and each time the supervisor missed
  // ROBOT_STATE long enough to hold the robot (five holds 61.4 s of robot time apart in one
  // run, none with the log in memory). Advice only: a failure here loses nothing.
  sync_file_range(fileno(log_->f), 0, 0, SYNC_FILE_RANGE_WRITE);
  return true;
}

void LogRecorder::fail(const char* what) {
  // The log may end in a partial event: nothing more is appended to it (readers would take
  // what follows for the rest of that event).
  first_error_ = std::string(what) + " '" + path_ + "' failed" +
                 (errno != 0 ? std::string(": ") + std::strerror(errno) : std::string()) +
                 "; the log is complete only up to an unknown point before event " +
                 std::to_string(recorded_);
}

}  // namespace vitreo
