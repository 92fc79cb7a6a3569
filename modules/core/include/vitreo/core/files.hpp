#pragma once
// Why a file given as input cannot be read, so that an error can name the cause: a missing
// file, a directory given where a file belongs, or one without read permission; and why a log
// to be recorded may not be created.

#include <string>
#include <vector>

namespace vitreo {

/// "" if `path` is a regular file this process may read, else why not: "no such file",
/// "a directory, not a file", "not a regular file" or the system's reason (e.g. "Permission
/// denied").
std::string why_unreadable(const std::string& path);

/// "" if `path` may be written without touching it now: an existing file this process may
/// write, or a new one in a directory it may write to, and none of `inputs` (the files the run
/// reads: writing one would replace what it was made from); else why not. (Opening it to find
/// out would truncate a previous report before the work that replaces it has succeeded.)
std::string why_unwritable(const std::string& path, const std::vector<std::string>& inputs = {});

/// "" if a log may be recorded to `path`: nothing is there, or `overwrite` and it is not a
/// directory; else why not, naming the path (a run's record is not lost unasked: lcm-logger
/// refuses an existing file too).
std::string new_log_problem(const std::string& path, bool overwrite);

}  // namespace vitreo
