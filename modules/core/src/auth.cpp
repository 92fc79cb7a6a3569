#include "vitreo/core/auth.hpp"

// SHA256_Init/Update/Final are deprecated in OpenSSL 3 in favour of EVP, whose contexts are
// allocated per use (and EVP_MD_CTX_copy_ex reallocates in 3.0): the plain state struct is what
// a per-tick tag without allocation needs.
#define OPENSSL_SUPPRESS_DEPRECATED
#include <openssl/crypto.h>
#include <openssl/rand.h>
#include <openssl/sha.h>
#include <sys/stat.h>

#include <algorithm>
#include <cassert>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "vitreo/core/files.hpp"

namespace vitreo {

struct AuthKey::Pads {
  SHA256_CTX inner, outer;
  ~Pads() { OPENSSL_cleanse(this, sizeof(*this)); }
};

AuthKey AuthKey::from_bytes(std::vector<uint8_t> bytes) {
  if (bytes.size() < 32) throw std::runtime_error("authentication key shorter than 32 bytes");
  constexpr size_t kBlock = SHA256_CBLOCK;
  std::array<uint8_t, kBlock> block{};  // the key, zero-padded; hashed first if longer
  if (bytes.size() > kBlock) {
    SHA256(bytes.data(), bytes.size(), block.data());
  } else {
    std::copy(bytes.begin(), bytes.end(), block.begin());
  }
  auto pads = std::make_shared<Pads>();
  std::array<uint8_t, kBlock> padded{};
  for (size_t i = 0; i < kBlock; ++i) padded[i] = block[i] ^ 0x36;
  SHA256_Init(&pads->inner);
  SHA256_Update(&pads->inner, padded.data(), kBlock);
  for (size_t i = 0; i < kBlock; ++i) padded[i] = block[i] ^ 0x5c;
  SHA256_Init(&pads->outer);
  SHA256_Update(&pads->outer, padded.data(), kBlock);
  // Key material is not left behind on the stack, nor in this function's copy of the key.
  OPENSSL_cleanse(block.data(), block.size());
  OPENSSL_cleanse(padded.data(), padded.size());
  OPENSSL_cleanse(bytes.data(), bytes.size());
  AuthKey key;
  key.pads_ = std::move(pads);
  return key;
}

AuthKey AuthKey::load(const std::string& path) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) {
    throw std::runtime_error(path +
                             ": cannot read the command key file (scripts/launch creates it)");
  }
  if (const std::string why = why_unreadable(path); !why.empty()) {
    throw std::runtime_error(path + ": cannot read the command key file (" + why + ")");
  }
  if ((info.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    throw std::runtime_error(path + ": command key file is readable by others; chmod 600 it");
  }
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  std::string hex;
  for (char c : text.str()) {
    if (std::isspace(static_cast<unsigned char>(c))) continue;
    if (!std::isxdigit(static_cast<unsigned char>(c))) {
      throw std::runtime_error(path + ": command key file must hold hexadecimal digits only");
    }
    hex += c;
  }
  if (hex.size() < 64 || hex.size() % 2 != 0) {
    throw std::runtime_error(path + ": command key must be at least 64 hex digits (32 bytes)");
  }
  std::vector<uint8_t> bytes;
  for (size_t i = 0; i < hex.size(); i += 2) {
    bytes.push_back(static_cast<uint8_t>(std::stoi(hex.substr(i, 2), nullptr, 16)));
  }
  return from_bytes(std::move(bytes));
}

void AuthKey::create_if_missing(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::exists(path, ec)) return;
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  std::array<uint8_t, 32> bytes{};
  if (RAND_bytes(bytes.data(), static_cast<int>(bytes.size())) != 1) {
    throw std::runtime_error("cannot draw random bytes for a command key");
  }
  const mode_t old_mask = ::umask(077);
  std::ofstream out(path);
  ::umask(old_mask);
  static const char* digits = "0123456789abcdef";
  for (uint8_t b : bytes) out << digits[b >> 4] << digits[b & 15];
  out << "\n";
  if (!out) throw std::runtime_error(path + ": cannot write the command key file");
}

AuthTag AuthKey::tag(const uint8_t* data, size_t size) const {
  static_assert(std::tuple_size<AuthTag>::value == SHA256_DIGEST_LENGTH);
  assert(pads_ != nullptr && "a key made by from_bytes or load (not a moved-from one)");
  AuthTag inner_digest{}, result{};
  SHA256_CTX state = pads_->inner;
  SHA256_Update(&state, data, size);
  SHA256_Final(inner_digest.data(), &state);
  state = pads_->outer;
  SHA256_Update(&state, inner_digest.data(), inner_digest.size());
  SHA256_Final(result.data(), &state);
  return result;
}

}  // namespace vitreo
