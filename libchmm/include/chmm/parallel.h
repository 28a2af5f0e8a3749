// Running one piece of work on several threads: what the E steps and the front ends share.
#pragma once

#include <exception>
#include <functional>
#include <thread>
#include <vector>

namespace chmm {

// Calls body(w) for w = 0..workers-1, body(0) on the calling thread and the others on threads of
// their own, waits for all, then rethrows the first exception any of them threw (by worker).
inline void RunWorkers(int workers, const std::function<void(int worker)>& body) {
  if (workers < 1) workers = 1;
  std::vector<std::exception_ptr> errors(workers);
  auto run = [&](int w) {
    try {
      body(w);
    } catch (...) {
      errors[w] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < workers; ++w) pool.emplace_back(run, w);
  run(0);
  for (std::thread& t : pool) t.join();
  for (const std::exception_ptr& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

}  // namespace chmm
