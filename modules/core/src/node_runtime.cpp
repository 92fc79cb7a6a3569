#include "vitreo/core/node_runtime.hpp"

#include <cerrno>
#include <iostream>

#include "vitreo/core/node_cli.hpp"

namespace vitreo {

std::unique_ptr<lcm::LCM> open_lcm(const std::string& url, const std::string& program) {
  auto lcm = std::make_unique<lcm::LCM>(url);
  if (!lcm->good()) {
    std::cerr << program << ": cannot open LCM at '" << url << "'.";
    if (url.rfind("udpm://", 0) == 0) {
      std::cerr << " Usually there is no multicast route; as root: "
                   "'ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo', "
                   "or run inside a private network namespace (see DEVELOPERS.md, Networking).";
    }
    std::cerr << "\n";
    return nullptr;
  }
  return lcm;
}

int drain(lcm::LCM& lcm) {
  int handled = 0;
  while (lcm.handleTimeout(0) > 0) ++handled;
  return handled;
}

int run_event_loop(lcm::LCM& lcm, int timeout_ms, const std::function<void()>& on_cycle) {
  while (!g_shutdown_requested.load()) {
    const int status = lcm.handleTimeout(timeout_ms);
    // A signal (the shutdown request itself, or one the process ignores) interrupts LCM's wait:
    // that is not a failure of LCM.
    if (status < 0 && errno == EINTR) continue;
    if (status < 0) return 1;
    if (status > 0) drain(lcm);
    on_cycle();
  }
  return 0;
}

int guarded_main(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const std::exception& error) {
    std::cerr << program << ": " << error.what() << "\n";
  } catch (...) {
    std::cerr << program << ": unknown error\n";
  }
  return 1;
}

}  // namespace vitreo
