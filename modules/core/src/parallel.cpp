#include "vitreo/core/parallel.hpp"

#include <time.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

namespace vitreo {
namespace {

// What this thread's parallel_for calls added to its critical path beyond its own CPU time.
thread_local double helpers_beyond_own_ms = 0.0;
// Set while this thread runs bodies: a parallel_for inside one runs in order (the cores are
// taken already).
thread_local bool running_bodies = false;

}  // namespace

void parallel_for(int count, int threads, const std::function<void(int)>& body) {
  if (count <= 0) return;
  const int helpers = running_bodies ? 0 : std::min(threads, count) - 1;
  if (helpers <= 0) {
    for (int i = 0; i < count; ++i) body(i);
    return;
  }
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  // Per thread (the caller's last): its CPU time, and the lowest index that threw with its
  // exception. Each slot is written by its own thread only, and read after the joins.
  const auto slots = static_cast<size_t>(helpers + 1);
  std::vector<double> cpu_ms(slots, 0.0);
  std::vector<int> failed_index(slots, count);
  std::vector<std::exception_ptr> failure(slots);
  auto work = [&](size_t slot) {
    const double cpu0 = thread_cpu_ms();
    running_bodies = true;
    while (!failed.load(std::memory_order_relaxed)) {
      const int i = next.fetch_add(1, std::memory_order_relaxed);
      if (i >= count) break;
      try {
        body(i);
      } catch (...) {
        failed_index[slot] = i;
        failure[slot] = std::current_exception();
        failed.store(true, std::memory_order_relaxed);
      }
    }
    running_bodies = false;
    cpu_ms[slot] = thread_cpu_ms() - cpu0;
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(helpers));
  for (int h = 0; h < helpers; ++h) {
    try {
      pool.emplace_back(work, static_cast<size_t>(h));
    } catch (const std::system_error&) {
      break;  // no thread to be had: the threads there are share the work (the caller at least)
    }
  }
  work(slots - 1);
  for (std::thread& t : pool) t.join();
  const double slowest_helper_ms = *std::max_element(cpu_ms.begin(), cpu_ms.end() - 1);  // 0: none
  helpers_beyond_own_ms += std::max(0.0, slowest_helper_ms - cpu_ms.back());
  const auto first = std::min_element(failed_index.begin(), failed_index.end());
  if (*first < count)
    std::rethrow_exception(failure[static_cast<size_t>(first - failed_index.begin())]);
}

std::thread start_std_thread(std::function<void()> body) { return std::thread(std::move(body)); }

bool try_start_thread(const ThreadStart& start, std::function<void()> body, std::thread* thread) {
  try {
    *thread = start(std::move(body));
  } catch (const std::system_error&) {
    return false;
  }
  return true;
}

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

double critical_path_cpu_ms() { return thread_cpu_ms() + helpers_beyond_own_ms; }

}  // namespace vitreo
