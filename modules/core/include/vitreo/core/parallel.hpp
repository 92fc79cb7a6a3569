#pragma once
// Work shared out over threads, with results that do not depend on how many.
//
// The planner's root finding along a layer's rays is most of a plan (each ray its own), so a
// plan can use the machine's second core. Every index is run once, by whichever thread takes
// it next; a body that writes only its own index's results therefore gives the same results
// for every thread count and every schedule (the tests compare 1, 2 and 3 threads bit for bit).

#include <semaphore.h>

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

/// How a JobThread starts its thread: std::thread by default. A test's seam may throw
/// std::system_error instead, as std::thread does where the system has no thread to give;
/// otherwise it must return the running thread.
using ThreadStart = std::function<std::thread(std::function<void()>)>;
std::thread start_std_thread(std::function<void()> body);

/// One job at a time on a thread of its own (a node's planning or mesh thread): started, polled
/// for done, joined. The thread is made for the first job and kept for the next ones, so that
/// starting and joining a job (from the supervisor's real-time event loop, say) makes no thread
/// and frees none: a job is handed over and its end collected through semaphores, which neither
/// allocate nor lock. Its parallel_for helpers are kept with it.
class JobThread {
 public:
  JobThread();
  JobThread(const JobThread&) = delete;
  JobThread& operator=(const JobThread&) = delete;
  /// Waits for a job in flight, then ends the thread.
  ~JobThread();

  /// Test seam: how the thread is started. A thread kept from before ends at the next start(),
  /// which then starts one this way.
  void set_start(ThreadStart start) {
    start_ = std::move(start);
    replace_thread_ = true;
  }
  /// Hands job to the thread (made now if there is none yet); false, with nothing running,
  /// where no thread can be had. Throws std::logic_error while a job is running or not yet
  /// joined. A job that captures no more than a pointer or two is stored without allocating.
  /// The job must not throw (as with std::thread, that ends the program): a node's job catches
  /// what its work throws and reports it.
  bool start(std::function<void()> job);
  /// Started and not yet joined.
  bool running() const { return running_; }
  /// The job has returned (join() then does not wait for it).
  bool done() const { return done_.load(std::memory_order_acquire); }
  /// Waits for the job to return, if one is running.
  void join();

 private:
  void serve();
  void end_thread();

  ThreadStart start_ = start_std_thread;
  std::thread thread_;
  std::function<void()> job_;
  bool running_ = false;
  bool stopping_ = false;
  bool replace_thread_ = false;
  std::atomic<bool> done_{false};
  sem_t wake_;      // posted for each job handed over, and to stop
  sem_t finished_;  // posted when a job has returned
};

/// This thread's CPU time [ms] (for reports only).
double thread_cpu_ms();

/// This thread's CPU time [ms], plus for every parallel_for it ran the CPU time its slowest
/// helper took beyond the caller's own share: the CPU time along the critical path, which is
/// the latency where every thread has a core of its own. For reports only.
double critical_path_cpu_ms();

}  // namespace vitreo
