#pragma once
// Per-call timing for the distribution benchmarks (bench_cycle, bench_learning): each call is
// timed with a steady_clock pair, the pair's own cost (its median, measured in the same run) is
// subtracted, and median and p99 are read off the sorted samples. thread_cpu_ns gives the
// thread's CPU time, for shares of a core.
#include <algorithm>
#include <chrono>
#include <cstddef>
#include <ctime>
#include <vector>

namespace stagectl::bench {

using Clock = std::chrono::steady_clock;

// The q-quantile (0..1) of v, nearest rank; sorts v.
inline double percentile(std::vector<double>& v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

// The median cost of one back-to-back steady_clock::now() pair [ns].
inline double clock_overhead_ns() {
  std::vector<double> samples(20000);
  for (auto& s : samples) {
    const auto a = Clock::now();
    const auto b = Clock::now();
    s = std::chrono::duration<double, std::nano>(b - a).count();
  }
  return percentile(samples, 0.5);
}

inline double elapsed_ns(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::nano>(b - a).count();
}

// The calling thread's CPU time [ns]: what a core spent on it, without the time another
// process held the core (which a steady_clock pair counts on a loaded machine).
inline double thread_cpu_ns() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e9 + static_cast<double>(t.tv_nsec);
}

}  // namespace stagectl::bench
