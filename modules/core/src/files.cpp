#include "vitreo/core/files.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

namespace vitreo {

std::string why_unreadable(const std::string& path) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) {
    return errno == ENOENT || errno == ENOTDIR ? "no such file" : std::strerror(errno);
  }
  if (S_ISDIR(info.st_mode)) return "a directory, not a file";
  if (!S_ISREG(info.st_mode)) return "not a regular file";
  if (::access(path.c_str(), R_OK) != 0) return std::strerror(errno);
  return "";
}

std::string why_unwritable(const std::string& path, const std::vector<std::string>& inputs) {
  struct stat info {};
  if (::stat(path.c_str(), &info) == 0) {
    if (S_ISDIR(info.st_mode)) return "a directory, not a file";
    for (const std::string& input : inputs) {
      struct stat read {};
      if (::stat(input.c_str(), &read) == 0 && read.st_dev == info.st_dev &&
          read.st_ino == info.st_ino) {
        return "it is the input " + input + " itself";
      }
    }
    return ::access(path.c_str(), W_OK) == 0 ? "" : std::strerror(errno);
  }
  if (errno != ENOENT) return std::strerror(errno);
  const std::string parent = std::filesystem::path(path).parent_path().string();
  const std::string directory = parent.empty() ? "." : parent;
  if (::stat(directory.c_str(), &info) != 0 || !S_ISDIR(info.st_mode)) {
    return "no such directory: " + directory;
  }
  return ::access(directory.c_str(), W_OK | X_OK) == 0 ? "" : std::strerror(errno);
}

std::string new_log_problem(const std::string& path, bool overwrite) {
  struct stat info {};
  if (::stat(path.c_str(), &info) != 0) return "";  // nothing there (creating it may still fail)
  if (S_ISDIR(info.st_mode)) return path + ": a directory, not a log file";
  if (!overwrite) return path + ": exists already (give --force to overwrite it)";
  return "";
}

}  // namespace vitreo
