#include "vitreo/core/parallel.hpp"

#include <time.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <stdexcept>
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

// The helper threads of one calling thread's parallel_for calls, kept from call to call:
// starting and joining a thread costs about 40 us here, and a re-plan makes about 25 calls.
// They are started as a call first needs them and joined when the calling thread ends.
class Helpers {
 public:
  Helpers() = default;
  Helpers(const Helpers&) = delete;
  Helpers& operator=(const Helpers&) = delete;
  ~Helpers() { release(); }

  /// Joins the helpers; a later start() starts new ones.
  void release() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    for (std::thread& t : threads_) t.join();
    threads_.clear();
    const std::lock_guard<std::mutex> lock(mutex_);
    stop_ = false;
  }

  /// Starts work(slot) for the slots [0, n) on helper threads, as many as can be had (fewer
  /// where the system has no more to give). wait() before the next.
  void start(int n, const std::function<void(size_t)>& work) {
    while (static_cast<int>(threads_.size()) < n) {
      try {
        threads_.emplace_back([this, slot = threads_.size()] { serve(slot); });
      } catch (const std::system_error&) {
        break;
      }
    }
    const int used = std::min(n, static_cast<int>(threads_.size()));
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      work_ = &work;
      used_ = used;
      pending_ = used;
      ++generation_;
    }
    wake_.notify_all();
  }

  /// Until every helper that start() gave work is done with it.
  void wait() {
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [this] { return pending_ == 0; });
    work_ = nullptr;
  }

 private:
  void serve(size_t slot) {
    uint64_t seen = 0;
    for (;;) {
      const std::function<void(size_t)>* work = nullptr;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return stop_ || generation_ != seen; });
        if (stop_) return;
        seen = generation_;
        if (static_cast<int>(slot) >= used_) continue;
        work = work_;
      }
      (*work)(slot);
      const std::lock_guard<std::mutex> lock(mutex_);
      if (--pending_ == 0) done_.notify_one();
    }
  }

  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(size_t)>* work_ = nullptr;
  int used_ = 0, pending_ = 0;
  uint64_t generation_ = 0;
  bool stop_ = false;
};

thread_local Helpers helpers_of_this_thread;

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
  // exception. Each slot is written by its own thread only, and read once the helpers are done.
  const auto slots = static_cast<size_t>(helpers + 1);
  std::vector<double> cpu_ms(slots, 0.0);
  std::vector<int> failed_index(slots, count);
  std::vector<std::exception_ptr> failure(slots);
  const std::function<void(size_t)> work = [&](size_t slot) {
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
  // Where no thread can be had, the threads there are share the work (the caller at least).
  helpers_of_this_thread.start(helpers, work);
  work(slots - 1);
  helpers_of_this_thread.wait();
  const double slowest_helper_ms = *std::max_element(cpu_ms.begin(), cpu_ms.end() - 1);  // 0: none
  helpers_beyond_own_ms += std::max(0.0, slowest_helper_ms - cpu_ms.back());
  const auto first = std::min_element(failed_index.begin(), failed_index.end());
  if (*first < count)
    std::rethrow_exception(failure[static_cast<size_t>(first - failed_index.begin())]);
}

std::thread start_std_thread(std::function<void()> body) { return std::thread(std::move(body)); }

JobThread::JobThread() {
  sem_init(&wake_, 0, 0);
  sem_init(&finished_, 0, 0);
}

JobThread::~JobThread() {
  join();
  end_thread();
  sem_destroy(&wake_);
  sem_destroy(&finished_);
}

void JobThread::end_thread() {
  if (!thread_.joinable()) return;
  stopping_ = true;
  sem_post(&wake_);
  thread_.join();
  stopping_ = false;
}

bool JobThread::start(std::function<void()> job) {
  // Handing a job over while one runs would overwrite it, and an unjoined one leaves its
  // semaphore posted for the next join.
  if (running_) throw std::logic_error("JobThread::start while a job is running or unjoined");
  if (replace_thread_) {
    end_thread();
    replace_thread_ = false;
  }
  if (!thread_.joinable()) {
    try {
      thread_ = start_([this] { serve(); });
    } catch (const std::system_error&) {
      return false;
    }
  }
  job_ = std::move(job);
  done_.store(false, std::memory_order_relaxed);
  running_ = true;
  sem_post(&wake_);  // publishes job_ to the thread
  return true;
}

namespace {

// Waits for a post; a signal that interrupts the wait is no post.
void wait_for_post(sem_t* semaphore) {
  while (sem_wait(semaphore) != 0) {
    if (errno != EINTR) std::terminate();  // not a valid semaphore: a programming error
  }
}

}  // namespace

void JobThread::join() {
  if (!running_) return;
  wait_for_post(&finished_);
  running_ = false;
}

void JobThread::serve() {
  for (;;) {
    wait_for_post(&wake_);
    if (stopping_) return;
    job_();
    job_ = nullptr;  // what it holds is freed here, not on the thread that hands the next one
    done_.store(true, std::memory_order_release);
    sem_post(&finished_);
  }
}

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

double critical_path_cpu_ms() { return thread_cpu_ms() + helpers_beyond_own_ms; }

}  // namespace vitreo
