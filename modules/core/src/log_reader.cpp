#include "vitreo/core/log_reader.hpp"

#include <sys/stat.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "vitreo/core/files.hpp"

namespace vitreo {
namespace {

constexpr uint32_t kSyncWord = 0xEDA1DA01;
// Sync word, event number, timestamp, channel length, data length (big-endian).
constexpr int64_t kHeaderBytes = 4 + 8 + 8 + 4 + 4;
// LCM's reader refuses a channel name this long or longer.
constexpr int64_t kChannelLengthLimit = 1000;

int64_t big_endian(const uint8_t* bytes, int count) {
  uint64_t value = 0;
  for (int i = 0; i < count; ++i) value = (value << 8) | bytes[i];
  return count == 4 ? static_cast<int32_t>(static_cast<uint32_t>(value))
                    : static_cast<int64_t>(value);
}

std::string checked_path(const std::string& path) {
  if (const std::string why = why_unreadable(path); !why.empty()) {
    throw std::runtime_error(path + ": cannot read the LCM log (" + why + ")");
  }
  return path;
}

}  // namespace

LogReader::LogReader(const std::string& path)
    : path_(checked_path(path)), file_(std::fopen(path_.c_str(), "rb")) {
  struct stat info {};
  if (file_ == nullptr || fstat(fileno(file_.get()), &info) != 0) {
    throw std::runtime_error(path_ + ": cannot read the LCM log (" + std::strerror(errno) + ")");
  }
  file_size_ = static_cast<int64_t>(info.st_size);
}

const lcm::LogEvent* LogReader::next() {
  FILE* const file = file_.get();
  std::string bad_in_gap;  // the first event in the bytes skipped now whose lengths are wrong
  while (!stopped_) {
    // The next sync word: bytes before it are not an event, and are skipped.
    if (position_ != scan_from_ && std::fseek(file, static_cast<long>(scan_from_), SEEK_SET) != 0) {
      break;
    }
    position_ = scan_from_;
    uint32_t window = 0;
    int64_t sync_at = -1;
    while (sync_at < 0) {
      const int c = std::getc(file);
      if (c == EOF) break;
      window = (window << 8) | static_cast<uint32_t>(c);
      if (++position_ - scan_from_ >= 4 && window == kSyncWord) sync_at = position_ - 4;
    }
    std::array<uint8_t, kHeaderBytes - 4> header{};
    if (sync_at < 0 || std::fread(header.data(), 1, header.size(), file) != header.size()) break;
    position_ += static_cast<int64_t>(header.size());
    const int64_t channel_bytes = big_endian(&header[16], 4);
    const int64_t data_bytes = big_endian(&header[20], 4);
    if (channel_bytes <= 0 || channel_bytes >= kChannelLengthLimit || data_bytes < 0 ||
        sync_at + kHeaderBytes + channel_bytes + data_bytes > file_size_) {
      // Not an event after all (a damaged header, or a sync word inside another's data): look
      // for the next sync word after this one.
      if (bad_in_gap.empty()) {
        bad_in_gap = "the event at offset " + std::to_string(sync_at) + " gives a channel of " +
                     std::to_string(channel_bytes) + " and data of " + std::to_string(data_bytes) +
                     " bytes, " + std::to_string(file_size_ - sync_at - kHeaderBytes) +
                     " bytes before the file's end";
      }
      scan_from_ = sync_at + 1;
      continue;
    }
    channel_.resize(static_cast<size_t>(channel_bytes));
    data_.resize(static_cast<size_t>(data_bytes));
    if (std::fread(channel_.data(), 1, channel_.size(), file) != channel_.size() ||
        std::fread(data_.data(), 1, data_.size(), file) != data_.size()) {
      break;  // the file shrank while it was read
    }
    if (sync_at > events_end_ && skipped_.empty()) {
      skipped_ = std::to_string(sync_at - events_end_) + " bytes at offset " +
                 std::to_string(events_end_) + " are not an event (skipped" +
                 (bad_in_gap.empty() ? "" : "; " + bad_in_gap) + ")";
    }
    events_end_ = scan_from_ = position_ = sync_at + kHeaderBytes + channel_bytes + data_bytes;
    ++events_;
    event_.eventnum = big_endian(&header[0], 8);
    event_.timestamp = big_endian(&header[8], 8);
    event_.channel = channel_;
    event_.datalen = static_cast<int32_t>(data_bytes);
    event_.data = data_.data();
    return &event_;
  }
  if (!stopped_) tail_bad_event_ = bad_in_gap;
  stopped_ = true;
  return nullptr;
}

std::string LogReader::damage() const {
  std::string damage = skipped_;
  if (events_end_ < file_size_) {
    if (!damage.empty()) damage += "; and ";
    damage += "the last " + std::to_string(file_size_ - events_end_) + " bytes (from offset " +
              std::to_string(events_end_) + ") are not a complete event" +
              (tail_bad_event_.empty() ? "" : " (" + tail_bad_event_ + ")") +
              ": the log is truncated or garbled there";
  }
  return damage.empty() ? damage : path_ + ": " + damage;
}

void LogReader::expect_events() const {
  if (events_ > 0) return;
  if (file_size_ == 0) throw std::runtime_error(path_ + ": empty file, not an LCM log");
  if (!tail_bad_event_.empty()) {
    throw std::runtime_error(path_ + ": no readable event: " + tail_bad_event_ +
                             " (a damaged log, or not an LCM log)");
  }
  throw std::runtime_error(path_ + ": not an LCM log (no event in its " +
                           std::to_string(file_size_) + " bytes)");
}

}  // namespace vitreo
