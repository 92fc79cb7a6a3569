#include "heap_counter.hpp"

#include <malloc.h>
#include <Eigen/Core>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace {
// Plain thread-locals of the executable: reading them needs no allocation.
thread_local int64_t t_allocations = 0;
thread_local int t_uncounted_scopes = 0;
void count() {
  if (t_uncounted_scopes == 0) ++t_allocations;
}
}  // namespace

#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
// glibc's own entry points; the replacements count and forward to them, and glibc's free
// releases what they return.
extern "C" {
void* __libc_malloc(size_t size);
void* __libc_calloc(size_t count, size_t size);
void* __libc_realloc(void* p, size_t size);
void* __libc_memalign(size_t alignment, size_t size);
void* __libc_valloc(size_t size);
void* __libc_pvalloc(size_t size);

void* malloc(size_t size) {
  count();
  return __libc_malloc(size);
}
void* calloc(size_t n, size_t size) {
  count();
  return __libc_calloc(n, size);
}
void* realloc(void* p, size_t size) {
  count();
  return __libc_realloc(p, size);
}
void* memalign(size_t alignment, size_t size) {
  count();
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(size_t alignment, size_t size) {
  count();
  return __libc_memalign(alignment, size);
}
void* valloc(size_t size) {
  count();
  return __libc_valloc(size);
}
void* pvalloc(size_t size) {
  count();
  return __libc_pvalloc(size);
}
int posix_memalign(void** out, size_t alignment, size_t size) {
  if (alignment == 0 || alignment % sizeof(void*) != 0 || (alignment & (alignment - 1)) != 0) {
    return EINVAL;
  }
  count();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}
#endif

namespace vitreo::testing {

int64_t heap_allocations() { return t_allocations; }

UncountedScope::UncountedScope() { ++t_uncounted_scopes; }
UncountedScope::~UncountedScope() { --t_uncounted_scopes; }

namespace {
// The volatile pointers keep the compiler from eliding an allocation it can see is unused.
template <typename Allocate>
bool raises_the_count(Allocate allocate) {
  const int64_t before = heap_allocations();
  allocate();
  return heap_allocations() > before;
}
struct alignas(64) OverAligned {
  char bytes[64];
};
volatile double g_sink = 0.0;
}  // namespace

bool heap_allocations_are_counted() {
  return kHeapCanBeCounted && raises_the_count([] {
           void* volatile p = std::malloc(64);
           std::free(p);
         }) &&
         raises_the_count([] {
           void* volatile p = std::calloc(8, 8);
           std::free(p);
         }) &&
         raises_the_count([] {
           void* volatile p = std::realloc(nullptr, 64);
           std::free(p);
         }) &&
         raises_the_count([] {
           void* volatile p = std::aligned_alloc(64, 128);
           std::free(p);
         }) &&
         raises_the_count([] {
           void* p = nullptr;
           if (posix_memalign(&p, 64, 128) == 0) std::free(p);
         }) &&
         raises_the_count([] {
           void* volatile p = memalign(64, 128);
           std::free(p);
         }) &&
         raises_the_count([] {
           void* volatile p = valloc(64);
           std::free(p);
         }) &&
         raises_the_count([] {
           int* volatile p = new int(1);
           delete p;
         }) &&
         raises_the_count([] {
           int* volatile p = new int[16];
           delete[] p;
         }) &&
         raises_the_count([] {
           int* volatile p = new (std::nothrow) int(1);
           delete p;
         }) &&
         raises_the_count([] {
           OverAligned* volatile p = new OverAligned;
           delete p;
         }) &&
         raises_the_count([] {
           const Eigen::VectorXd v = Eigen::VectorXd::Constant(64, 1.0);
           g_sink = v.sum();
         });
}

}  // namespace vitreo::testing
