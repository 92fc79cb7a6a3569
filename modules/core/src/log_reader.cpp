#include "vitreo/core/log_reader.hpp"

#include <sys/stat.h>

#include <array>
#include <cstdio>
#include <stdexcept>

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
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) {
    throw std::runtime_error(path + ": cannot read the LCM log (no such file)");
  }
  if (S_ISDIR(info.st_mode)) throw std::runtime_error(path + ": is a directory, not an LCM log");
  return path;
}

}  // namespace

LogReader::LogReader(const std::string& path)
    : path_(checked_path(path)), file_(std::fopen(path_.c_str(), "rb")) {
  struct stat info {};
  if (file_ == nullptr || fstat(fileno(file_.get()), &info) != 0) {
    throw std::runtime_error(path_ + ": cannot read the LCM log");
  }
  file_size_ = static_cast<int64_t>(info.st_size);
}

const lcm::LogEvent* LogReader::next() {
  if (stopped_) return nullptr;
  FILE* const file = file_.get();
  // The next sync word: bytes before it are not an event, and are skipped as LCM's reader skips
  // them.
  uint32_t window = 0;
  int64_t at = events_end_, sync_at = -1;
  std::fseek(file, static_cast<long>(at), SEEK_SET);
  while (sync_at < 0) {
    const int c = std::getc(file);
    if (c == EOF) break;
    window = (window << 8) | static_cast<uint32_t>(c);
    if (++at - events_end_ >= 4 && window == kSyncWord) sync_at = at - 4;
  }
  std::array<uint8_t, kHeaderBytes - 4> header{};
  const bool whole_header =
      sync_at >= 0 && std::fread(header.data(), 1, header.size(), file) == header.size();
  const int64_t channel_bytes = whole_header ? big_endian(&header[16], 4) : 0;
  const int64_t data_bytes = whole_header ? big_endian(&header[20], 4) : 0;
  if (!whole_header || channel_bytes <= 0 || channel_bytes >= kChannelLengthLimit ||
      data_bytes < 0 || sync_at + kHeaderBytes + channel_bytes + data_bytes > file_size_) {
    if (whole_header) {
      bad_event_ = "the event at offset " + std::to_string(sync_at) + " gives a channel of " +
                   std::to_string(channel_bytes) + " and data of " + std::to_string(data_bytes) +
                   " bytes, " + std::to_string(file_size_ - sync_at - kHeaderBytes) +
                   " bytes before the file's end";
    }
    stopped_ = true;
    return nullptr;
  }
  channel_.resize(static_cast<size_t>(channel_bytes));
  data_.resize(static_cast<size_t>(data_bytes));
  if (std::fread(channel_.data(), 1, channel_.size(), file) != channel_.size() ||
      std::fread(data_.data(), 1, data_.size(), file) != data_.size()) {
    stopped_ = true;  // the file shrank while it was read
    return nullptr;
  }
  if (sync_at > events_end_ && skipped_.empty()) {
    skipped_ = std::to_string(sync_at - events_end_) + " bytes at offset " +
               std::to_string(events_end_) + " are not an event (skipped)";
  }
  events_end_ = sync_at + kHeaderBytes + channel_bytes + data_bytes;
  ++events_;
  event_.eventnum = big_endian(&header[0], 8);
  event_.timestamp = big_endian(&header[8], 8);
  event_.channel = channel_;
  event_.datalen = static_cast<int32_t>(data_bytes);
  event_.data = data_.data();
  return &event_;
}

std::string LogReader::damage() const {
  std::string damage = skipped_;
  if (events_end_ < file_size_) {
    if (!damage.empty()) damage += "; and ";
    damage += "the last " + std::to_string(file_size_ - events_end_) + " bytes (from offset " +
              std::to_string(events_end_) + ") are not a complete event" +
              (bad_event_.empty() ? "" : " (" + bad_event_ + ")") +
              ": the log is truncated or garbled there";
  }
  return damage.empty() ? damage : path_ + ": " + damage;
}

void LogReader::expect_events() const {
  if (events_ > 0) return;
  if (file_size_ == 0) throw std::runtime_error(path_ + ": empty file, not an LCM log");
  if (!bad_event_.empty()) {
    throw std::runtime_error(path_ + ": no readable event: " + bad_event_ +
                             " (a damaged log, or not an LCM log)");
  }
  throw std::runtime_error(path_ + ": not an LCM log (no event in its " +
                           std::to_string(file_size_) + " bytes)");
}

}  // namespace vitreo
