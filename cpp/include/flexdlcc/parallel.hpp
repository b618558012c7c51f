// Work over the independent intervals of a discretisation, split across threads.
#pragma once

#include <algorithm>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace flexdlcc {

// Calls work(begin, end) on contiguous ranges of [0, m), one range per thread (threads <= 0:
// the hardware concurrency), or once on [0, m) with one thread or below min_parallel items;
// rethrows the first exception a worker raised once all have finished.
template <class Work>
void parallel_ranges(int m, int threads, int min_parallel, Work&& work) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min(threads, m);
  if (threads <= 1 || m < min_parallel) {
    work(0, m);
    return;
  }
  std::exception_ptr error;
  std::mutex error_mutex;
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&, t] {
      try {
        work(m * t / threads, m * (t + 1) / threads);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    });
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace flexdlcc
