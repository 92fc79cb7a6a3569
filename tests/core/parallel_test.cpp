// parallel_for runs every index once whatever the thread count, really on helper threads,
// rethrows the lowest index's exception, runs nested calls in order, and counts a helper's CPU
// time on the caller's critical path.
#include "vitreo/core/parallel.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "../support/no_thread.hpp"

namespace vitreo {
namespace {

// Busy for at least ms of this thread's CPU time.
void burn_cpu_ms(double ms) {
  const double until = thread_cpu_ms() + ms;
  volatile double x = 0.0;
  while (thread_cpu_ms() < until) {
    for (int i = 0; i < 1000; ++i) x = x + 1e-9;
  }
}

TEST(ParallelFor, RunsEveryIndexOnceOnAnyNumberOfThreads) {
  for (const int threads : {0, 1, 2, 3, 8}) {
    for (const int count : {0, 1, 2, 7, 1000}) {
      std::vector<std::atomic<int>> runs(static_cast<size_t>(count));
      for (auto& r : runs) r = 0;
      parallel_for(count, threads, [&](int i) { ++runs[static_cast<size_t>(i)]; });
      for (int i = 0; i < count; ++i) {
        EXPECT_EQ(runs[static_cast<size_t>(i)].load(), 1)
            << "index " << i << " of " << count << " on " << threads << " threads";
      }
    }
  }
}

TEST(ParallelFor, RunsOnAHelperThreadWhileTheCallerIsBusy) {
  // Index 0 waits until index 1 has run: only another thread can run it meanwhile. (Bounded,
  // so that a missing helper fails the test instead of hanging it.)
  std::atomic<bool> second_done{false};
  std::thread::id first_thread, second_thread;
  bool waited_for_it = false;
  parallel_for(2, 2, [&](int i) {
    if (i == 1) {
      second_thread = std::this_thread::get_id();
      second_done = true;
      return;
    }
    first_thread = std::this_thread::get_id();
    for (long spins = 0; spins < 2000000000L && !second_done; ++spins) std::this_thread::yield();
    waited_for_it = second_done;
  });
  EXPECT_TRUE(waited_for_it);
  EXPECT_NE(first_thread, second_thread);
}

// A number for each thread that asks for one, new for every new thread (a thread's id may be
// reused once it has been joined).
std::atomic<int> threads_numbered{0};
int this_threads_number() {
  thread_local const int number = ++threads_numbered;
  return number;
}

TEST(ParallelFor, KeepsItsHelperThreadFromCallToCall) {
  // Each index waits until both have started, so the caller cannot take both: one runs on the
  // helper. Starting a thread per call cost about 40 us, 25 times per re-plan.
  auto helper_number = [] {
    std::atomic<int> started{0};
    int numbers[2] = {0, 0};
    parallel_for(2, 2, [&](int i) {
      numbers[i] = this_threads_number();
      ++started;
      for (long spins = 0; spins < 2000000000L && started < 2; ++spins) std::this_thread::yield();
    });
    EXPECT_EQ(started.load(), 2);
    const int caller = this_threads_number();
    EXPECT_TRUE(numbers[0] == caller || numbers[1] == caller);
    EXPECT_NE(numbers[0], numbers[1]) << "both ran on one thread";
    return numbers[0] == caller ? numbers[1] : numbers[0];
  };
  const int first = helper_number();
  for (int call = 1; call < 10; ++call) EXPECT_EQ(helper_number(), first) << "call " << call;
}

TEST(ParallelFor, RethrowsTheLowestIndexThatThrew) {
  for (const int threads : {1, 2, 4}) {
    try {
      parallel_for(100, threads, [](int i) {
        if (i == 37 || i == 80) throw std::runtime_error("index " + std::to_string(i));
      });
      ADD_FAILURE() << "nothing thrown on " << threads << " threads";
    } catch (const std::runtime_error& error) {
      EXPECT_STREQ(error.what(), "index 37") << threads << " threads";
    }
  }
}

TEST(ParallelFor, ANestedCallRunsInOrderOnTheBodysThread) {
  std::atomic<int> wrong_thread{0}, out_of_order{0}, runs{0};
  parallel_for(4, 2, [&](int) {
    const std::thread::id outer = std::this_thread::get_id();
    int expected = 0;
    parallel_for(50, 4, [&](int j) {
      if (std::this_thread::get_id() != outer) ++wrong_thread;
      if (j != expected++) ++out_of_order;
      ++runs;
    });
  });
  EXPECT_EQ(runs.load(), 200);
  EXPECT_EQ(wrong_thread.load(), 0);
  EXPECT_EQ(out_of_order.load(), 0);
}

TEST(ParallelFor, TheCriticalPathCountsTheSlowestThread) {
  // One index burns 60 ms of CPU, the other nothing: whichever thread takes it, the caller's
  // critical path grows by that much (the caller's own CPU time alone would not, when a helper
  // took it).
  const double before_ms = critical_path_cpu_ms();
  parallel_for(2, 2, [](int i) {
    if (i == 1) burn_cpu_ms(60.0);
  });
  const double grown_ms = critical_path_cpu_ms() - before_ms;
  EXPECT_GE(grown_ms, 60.0);
  // Counted once, not per thread or twice over (CPU time: the machine's load does not add).
  EXPECT_LT(grown_ms, 100.0);
  // In order on one thread it is the thread's own CPU time.
  const double cpu_before_ms = thread_cpu_ms(), path_before_ms = critical_path_cpu_ms();
  parallel_for(2, 1, [](int i) {
    if (i == 1) burn_cpu_ms(20.0);
  });
  EXPECT_NEAR(critical_path_cpu_ms() - path_before_ms, thread_cpu_ms() - cpu_before_ms, 1.0);
}

// A thread made per job cost a thread's start and join (and their allocations) on the caller's
// thread, the supervisor's real-time loop among them, at every model.
TEST(JobThread, KeepsItsThreadFromJobToJob) {
  JobThread job;
  int numbers[3] = {0, 0, 0};
  for (int& number : numbers) {
    ASSERT_TRUE(job.start([&number] { number = this_threads_number(); }));
    job.join();  // waits for the job
    EXPECT_FALSE(job.running());
  }
  EXPECT_NE(numbers[0], 0);
  EXPECT_NE(numbers[0], this_threads_number());
  EXPECT_EQ(numbers[1], numbers[0]);
  EXPECT_EQ(numbers[2], numbers[0]);
  // A job handed over while one runs would overwrite it.
  std::atomic<bool> go{false};
  ASSERT_TRUE(job.start([&] {
    while (!go.load()) std::this_thread::yield();
  }));
  EXPECT_THROW(job.start([] {}), std::logic_error);
  go.store(true);
  job.join();
  // Destroyed with a job in flight: it waits for the job first.
  std::atomic<bool> finished{false};
  {
    JobThread busy;
    ASSERT_TRUE(busy.start([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      finished.store(true);
    }));
  }
  EXPECT_TRUE(finished.load());
}

TEST(JobThread, RunsTheJobOrSaysThatNoThreadCouldBeHad) {
  std::atomic<bool> ran{false};
  JobThread job;
  EXPECT_FALSE(job.running());
  ASSERT_TRUE(job.start([&] { ran.store(true); }));
  EXPECT_TRUE(job.running());
  while (!job.done()) std::this_thread::yield();
  job.join();
  EXPECT_FALSE(job.running());
  EXPECT_TRUE(ran.load());
  // A system with no thread to give (the kept thread ends): false, the job not run, nothing
  // running.
  job.set_start(testing::no_thread_to_be_had);
  ran.store(false);
  EXPECT_FALSE(job.start([&] { ran.store(true); }));
  EXPECT_FALSE(job.running());
  EXPECT_FALSE(ran.load());
}

}  // namespace
}  // namespace vitreo
