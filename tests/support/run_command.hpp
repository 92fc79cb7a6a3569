#pragma once
// Runs a shell command for a test of an executable: its exit status (-1 if it did not exit),
// and what it printed on stdout and stderr together.

#include <sys/wait.h>

#include <cstdio>
#include <string>

namespace vitreo::testing {

inline int run_command(const std::string& command, std::string* output) {
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return -1;
  char buffer[512];
  output->clear();
  while (fgets(buffer, sizeof buffer, pipe)) *output += buffer;
  const int status = pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace vitreo::testing
