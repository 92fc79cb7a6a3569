#pragma once
// Authentication of command messages (ROBOT_COMMAND, OPERATOR). LCM has none: anyone on the
// multicast group can publish. A message's tag is HMAC-SHA256(key, encoding of the message with
// its tag zeroed), with a key shared through a file only its owner can read.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace vitreo {

using AuthTag = std::array<uint8_t, 32>;

/// A shared secret for HMAC-SHA256 tags.
class AuthKey {
 public:
  /// Reads a key file: hex text of at least 32 bytes (64 hex digits). Throws std::runtime_error
  /// naming the file if it is missing, malformed, too short, or readable by group or others.
  static AuthKey load(const std::string& path);
  /// Creates a key file with a fresh random key (mode 0600) unless it exists. Returns the path.
  static void create_if_missing(const std::string& path);
  static AuthKey from_bytes(std::vector<uint8_t> bytes);

  /// HMAC-SHA256 of data. Does not allocate: the nodes tag and check a command on every tick.
  AuthTag tag(const uint8_t* data, size_t size) const;

 private:
  // SHA-256 states after the key's inner and outer pads (RFC 2104), computed once: a tag then
  // costs the message's blocks and one more, with no allocation (OpenSSL's one-shot HMAC()
  // allocated 13 times per tag, fetching and freeing its contexts).
  struct Pads;
  std::shared_ptr<const Pads> pads_;
};

/// Signs and verifies LCM messages that have an `int8_t tag[32]` field. Keeps an encoding
/// buffer between calls, so steady-state use does not allocate.
class MessageSigner {
 public:
  explicit MessageSigner(AuthKey key) : key_(std::move(key)) {}

  template <typename T>
  void sign(T* msg) {
    zero_tag(msg);
    const AuthTag tag = compute(*msg);
    for (size_t i = 0; i < tag.size(); ++i) msg->tag[i] = static_cast<int8_t>(tag[i]);
  }

  /// Constant-time check of msg's tag.
  template <typename T>
  bool verify(const T& msg) {
    T copy = msg;
    zero_tag(&copy);
    const AuthTag expected = compute(copy);
    uint8_t difference = 0;
    for (size_t i = 0; i < expected.size(); ++i) {
      difference |= static_cast<uint8_t>(expected[i] ^ static_cast<uint8_t>(msg.tag[i]));
    }
    return difference == 0;
  }

 private:
  template <typename T>
  static void zero_tag(T* msg) {
    for (auto& byte : msg->tag) byte = 0;
  }
  template <typename T>
  AuthTag compute(const T& msg) {
    const int size = msg.getEncodedSize();
    if (static_cast<int>(buffer_.size()) < size) buffer_.resize(static_cast<size_t>(size));
    msg.encode(buffer_.data(), 0, size);
    return key_.tag(buffer_.data(), static_cast<size_t>(size));
  }

  AuthKey key_;
  std::vector<uint8_t> buffer_;
};

}  // namespace vitreo
