#pragma once
// Why a file given as input cannot be read, so that an error can name the cause: a missing
// file, a directory given where a file belongs, or one without read permission.

#include <string>

namespace vitreo {

/// "" if `path` is a regular file this process may read, else why not: "no such file",
/// "a directory, not a file", "not a regular file" or the system's reason (e.g. "Permission
/// denied").
std::string why_unreadable(const std::string& path);

}  // namespace vitreo
