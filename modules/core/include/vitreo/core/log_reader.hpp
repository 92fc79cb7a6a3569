#pragma once
// Reads an LCM log event by event, checking each event's lengths against the file before it
// reads the event, and says where the log is damaged.
//
// LCM's own reader (1.4) trusts an event's data length: it allocates what the field says and
// reads into it, and a damaged length of 2 GB made it read into a null pointer, a crash instead
// of an error. It also gave up on an intact event followed by bytes that are not one. This
// reader skips bytes that are not an event to the next sync word whose header is whole and
// whose lengths fit the file, so that one damaged event loses only itself, and reports both
// kinds of damage: bytes skipped between events, and a tail that is not a complete event.

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

namespace vitreo {

class LogReader {
 public:
  /// Opens the log. Throws std::runtime_error naming the path if it is missing, a directory or
  /// unreadable.
  explicit LogReader(const std::string& path);

  /// The next whole event (valid until the next call), or nullptr at the end of the log or of
  /// its readable part.
  const lcm::LogEvent* next();

  int64_t events() const { return events_; }
  int64_t file_size() const { return file_size_; }

  /// "" for an intact log, else its damage, naming the path and the offsets. Complete once
  /// next() has returned nullptr.
  std::string damage() const;

  /// Throws std::runtime_error naming the path if next() found no event at all: an empty file
  /// or one that is not an LCM log.
  void expect_events() const;

 private:
  struct Close {
    void operator()(std::FILE* file) const { std::fclose(file); }
  };
  std::string path_;
  std::unique_ptr<std::FILE, Close> file_;
  lcm::LogEvent event_{};
  std::string channel_;
  std::vector<uint8_t> data_;
  int64_t file_size_ = 0;
  int64_t events_ = 0;
  int64_t events_end_ = 0;  // where the last event read ended
  int64_t scan_from_ = 0;   // where the search for the next sync word starts
  int64_t position_ = 0;    // the file's position (a seek only where it differs)
  bool stopped_ = false;
  std::string skipped_;         // the first bytes skipped between events
  std::string tail_bad_event_;  // a header with wrong lengths in the tail, if there was one
};

}  // namespace vitreo
