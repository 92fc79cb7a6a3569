// Replaces lcm_publish for the tests on LCM's in-memory bus (memq://): what it allocates to queue
// a copy of the message is left out of the heap counter (heap_counter.hpp), and the call goes on
// to LCM's own lcm_publish. The libraries are static, so every publish of the nodes binds here.
#include <dlfcn.h>
#include <lcm/lcm.h>

#include <cstdio>
#include <cstdlib>

#include "heap_counter.hpp"

extern "C" int lcm_publish(lcm_t* lcm, const char* channel, const void* data,
                           unsigned int datalen) {
  using Publish = int (*)(lcm_t*, const char*, const void*, unsigned int);
  static const Publish lcms_own = [] {
    const auto found = reinterpret_cast<Publish>(dlsym(RTLD_NEXT, "lcm_publish"));
    if (found == nullptr) {
      std::fprintf(stderr, "memq_publish_uncounted: LCM's lcm_publish not found: %s\n", dlerror());
      std::abort();
    }
    return found;
  }();
  const vitreo::testing::UncountedScope uncounted;
  return lcms_own(lcm, channel, data, datalen);
}
