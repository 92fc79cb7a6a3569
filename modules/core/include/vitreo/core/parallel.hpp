#pragma once
// Work shared out over threads, with results that do not depend on how many.
//
// The planner's root finding along a layer's rays is most of a plan (each ray its own), so a
// plan can use the machine's second core. Every index is run once, by whichever thread takes
// it next; a body that writes only its own index's results therefore gives the same results
// for every thread count and every schedule (the tests compare 1, 2 and 3 threads bit for bit).

#include <atomic>
#include <functional>
#include <thread>
#include <utility>

namespace vitreo {

/// Runs body(i) for every i in [0, count), on `threads` threads at most (the caller's among
/// them; threads <= 1 or count <= 1 runs them in order on the caller's). Returns when all have
/// run. Called from inside a body, it runs in order on that body's thread. If bodies throw, the
/// exception of the lowest index is rethrown (the others are dropped) once every thread has
/// stopped; indices not yet taken are then not run.
/// The helper threads are kept from call to call, for each calling thread, and joined when it
/// ends.
void parallel_for(int count, int threads, const std::function<void(int)>& body);

/// Joins this thread's kept helpers now: for a job's thread that says it is done before it
/// ends, so that whoever joins it does not wait for them.
void release_helper_threads();

/// How a JobThread starts its thread: std::thread by default. A test's seam may throw
/// std::system_error instead, as std::thread does where the system has no thread to give;
/// otherwise it must return the running thread.
using ThreadStart = std::function<std::thread(std::function<void()>)>;
std::thread start_std_thread(std::function<void()> body);

/// One job at a time on a thread of its own (a node's planning or mesh thread): started, polled
/// for done, joined. The thread joins its parallel_for helpers before it says done, so that
/// whoever joins it (the supervisor's real-time event loop) does not wait for them.
class JobThread {
 public:
  JobThread() = default;
  JobThread(const JobThread&) = delete;
  JobThread& operator=(const JobThread&) = delete;
  ~JobThread() { join(); }

  /// Test seam: how the thread is started.
  void set_start(ThreadStart start) { start_ = std::move(start); }
  /// Starts job on a new thread; false, with nothing running, where no thread can be had. Not
  /// while one is running.
  bool start(std::function<void()> job);
  /// Started and not yet joined.
  bool running() const { return thread_.joinable(); }
  /// The job has returned (join() then does not wait for it).
  bool done() const { return done_.load(std::memory_order_acquire); }
  void join() {
    if (thread_.joinable()) thread_.join();
  }

 private:
  ThreadStart start_ = start_std_thread;
  std::thread thread_;
  std::atomic<bool> done_{false};
};

/// This thread's CPU time [ms] (for reports only).
double thread_cpu_ms();

/// This thread's CPU time [ms], plus for every parallel_for it ran the CPU time its slowest
/// helper took beyond the caller's own share: the CPU time along the critical path, which is
/// the latency where every thread has a core of its own. For reports only.
double critical_path_cpu_ms();

}  // namespace vitreo
