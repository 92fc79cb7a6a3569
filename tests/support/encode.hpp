#pragma once
// A message's LCM encoding, for tests that publish, inject or compare bytes.

#include <cstdint>
#include <vector>

namespace vitreo::testing {

template <typename T>
std::vector<uint8_t> encode(const T& msg) {
  std::vector<uint8_t> bytes(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  return bytes;
}

}  // namespace vitreo::testing
