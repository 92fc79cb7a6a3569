#pragma once
// Counts the calling thread's heap allocations at malloc itself: malloc, calloc, realloc and the
// aligned allocators (aligned_alloc, posix_memalign, memalign, valloc, pvalloc), so that every form
// of operator new (plain, array, nothrow, aligned) and Eigen's temporaries, which call malloc
// directly, are counted. heap_counter.cpp holds the replacements; tests/CMakeLists.txt links it
// into the executables that check that fixed-rate code does not allocate. Per thread, because the
// rule is the fixed-rate thread's: a node's job thread and LCM's receive thread may allocate
// meanwhile. Under a sanitizer malloc is the sanitizer's, and nothing is counted.
//
// memq_publish_uncounted.cpp (linked where tests run on the in-memory bus) leaves out what
// lcm_publish allocates: LCM's memq provider copies every message it queues, channel name and
// all, which the UDP provider the nodes run on does not (UdpRealtime.* check that on the
// simulator's loop, which publishes two messages a tick).

#include <cstdint>

namespace vitreo::testing {

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
inline constexpr bool kHeapCanBeCounted = false;
#else
inline constexpr bool kHeapCanBeCounted = true;
#endif

/// The calling thread's allocations since it started.
int64_t heap_allocations();

/// The positive control: true when each way of allocating above raises the count.
bool heap_allocations_are_counted();

/// While one lives, the calling thread's allocations are not counted.
class UncountedScope {
 public:
  UncountedScope();
  ~UncountedScope();
  UncountedScope(const UncountedScope&) = delete;
  UncountedScope& operator=(const UncountedScope&) = delete;
};

}  // namespace vitreo::testing

// For a GoogleTest test that counts allocations: skips it under a sanitizer, and fails it at
// once if the counter misses a way of allocating (a test that counted nothing would pass for
// ever).
#define VITREO_REQUIRE_HEAP_COUNTER()                                        \
  do {                                                                       \
    if (!::vitreo::testing::kHeapCanBeCounted)                               \
      GTEST_SKIP() << "malloc is the sanitizer's: nothing is counted";       \
    ASSERT_TRUE(::vitreo::testing::heap_allocations_are_counted())           \
        << "the heap counter misses a way of allocating (heap_counter.cpp)"; \
  } while (false)
