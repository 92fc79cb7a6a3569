#pragma once
// A thread start (vitreo::ThreadStart) for a system at its limit of threads: it throws, as
// std::thread does there. Tests give it to a node's set_thread_start to see its fallback.

#include <functional>
#include <system_error>
#include <thread>

namespace vitreo::testing {

[[noreturn]] inline std::thread no_thread_to_be_had(const std::function<void()>&) {
  throw std::system_error(std::make_error_code(std::errc::resource_unavailable_try_again));
}

}  // namespace vitreo::testing
