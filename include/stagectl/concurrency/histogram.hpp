#pragma once
// A lock-free histogram with fixed log-spaced bins for per-cycle statistics (wake-up latency,
// compute time, frame age, sequence gap). The bins are allocated at construction; record()
// is a handful of relaxed atomic operations: real-time safe, no allocation, no lock. Readers on
// any thread get a percentile from a relaxed snapshot of the bins (approximate while the
// writer runs, exact once it has stopped).
//
// Bins: [0, lo) is the underflow bin; then bins_per_decade log-spaced bins per decade from lo
// to hi; values ≥ hi go to the overflow bin. A percentile is reported as the upper edge of the
// bin it falls in, clamped to the observed min/max, so its relative resolution is
// 10^(1/bins_per_decade) − 1 (12 % at 20 bins per decade).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

namespace stagectl {

struct HistogramSummary {
  std::uint64_t count = 0;
  double min = 0.0;
  double mean = 0.0;
  double p50 = 0.0;
  double p99 = 0.0;
  double p999 = 0.0;
  double max = 0.0;
};

class LogHistogram {
 public:
  LogHistogram(double lo, double hi, int bins_per_decade = 20) {
    if (!(lo > 0.0) || !(hi > lo) || bins_per_decade < 1 || bins_per_decade > 1000 ||
        !std::isfinite(hi)) {
      throw std::invalid_argument(
          "LogHistogram: need 0 < lo < hi < inf and 1 ≤ bins_per_decade ≤ "
          "1000, got lo=" +
          std::to_string(lo) + " hi=" + std::to_string(hi));
    }
    lo_ = lo;
    hi_ = hi;
    scale_ = static_cast<double>(bins_per_decade);
    log_lo_ = std::log10(lo);
    log_bins_ = static_cast<std::size_t>(std::ceil((std::log10(hi) - log_lo_) * scale_));
    bins_ = std::make_unique<std::atomic<std::uint64_t>[]>(log_bins_ + 2);
    reset();
  }

  // Real-time safe. Non-finite values land in the overflow bin and leave min/max/sum alone.
  void record(double value) noexcept {
    bins_[bin_of(value)].fetch_add(1, std::memory_order_relaxed);
    count_.fetch_add(1, std::memory_order_relaxed);
    if (!std::isfinite(value)) return;
    // Single writer in practice; a relaxed CAS keeps it correct with several.
    add_double(sum_, value);
    double current = min_.load(std::memory_order_relaxed);
    while (value < current &&
           !min_.compare_exchange_weak(current, value, std::memory_order_relaxed)) {
    }
    current = max_.load(std::memory_order_relaxed);
    while (value > current &&
           !max_.compare_exchange_weak(current, value, std::memory_order_relaxed)) {
    }
  }

  // Not concurrent-safe with record() (construction-time or after the writer stopped).
  void reset() noexcept {
    for (std::size_t i = 0; i < log_bins_ + 2; ++i) bins_[i].store(0, std::memory_order_relaxed);
    count_.store(0, std::memory_order_relaxed);
    sum_.store(0.0, std::memory_order_relaxed);
    min_.store(std::numeric_limits<double>::infinity(), std::memory_order_relaxed);
    max_.store(-std::numeric_limits<double>::infinity(), std::memory_order_relaxed);
  }

  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  double max() const noexcept { return count() ? max_.load(std::memory_order_relaxed) : 0.0; }
  double min() const noexcept { return count() ? min_.load(std::memory_order_relaxed) : 0.0; }
  // The sum of the finite values recorded.
  double sum() const noexcept { return sum_.load(std::memory_order_relaxed); }
  double mean() const noexcept {
    const std::uint64_t n = count();
    return n ? sum_.load(std::memory_order_relaxed) / static_cast<double>(n) : 0.0;
  }

  // The p-quantile (p in [0, 1]); 0 when empty.
  double percentile(double p) const noexcept {
    std::uint64_t total = 0;
    for (std::size_t i = 0; i < log_bins_ + 2; ++i)
      total += bins_[i].load(std::memory_order_relaxed);
    if (total == 0) return 0.0;
    p = std::clamp(p, 0.0, 1.0);
    const auto rank = std::max<std::uint64_t>(
        1, static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(total))));
    std::uint64_t cumulative = 0;
    std::size_t bin = 0;
    for (; bin < log_bins_ + 2; ++bin) {
      cumulative += bins_[bin].load(std::memory_order_relaxed);
      if (cumulative >= rank) break;
    }
    const double observed_max = max();
    const double observed_min = min();
    double edge = bin >= log_bins_ + 1 ? observed_max : upper_edge(bin);
    return std::clamp(edge, observed_min, observed_max);
  }

  HistogramSummary summary() const noexcept {
    HistogramSummary s;
    s.count = count();
    s.min = min();
    s.mean = mean();
    s.p50 = percentile(0.5);
    s.p99 = percentile(0.99);
    s.p999 = percentile(0.999);
    s.max = max();
    return s;
  }

  std::size_t bin_count() const noexcept { return log_bins_ + 2; }
  std::uint64_t bin_value(std::size_t i) const noexcept {
    return i < log_bins_ + 2 ? bins_[i].load(std::memory_order_relaxed) : 0;
  }
  // Upper edge of bin i: lo for the underflow bin, +inf for the overflow bin.
  double upper_edge(std::size_t i) const noexcept {
    if (i == 0) return lo_;
    if (i >= log_bins_ + 1) return std::numeric_limits<double>::infinity();
    return std::pow(10.0, log_lo_ + static_cast<double>(i) / scale_);
  }
  std::size_t bin_of(double value) const noexcept {
    if (!(value < hi_)) return log_bins_ + 1;  // ≥ hi or NaN
    if (value < lo_) return 0;
    const double position = (std::log10(value) - log_lo_) * scale_;
    const auto index = static_cast<std::size_t>(std::max(0.0, std::floor(position)));
    return std::min(index, log_bins_ - 1) + 1;
  }

 private:
  static void add_double(std::atomic<double>& target, double value) noexcept {
    double current = target.load(std::memory_order_relaxed);
    while (!target.compare_exchange_weak(current, current + value, std::memory_order_relaxed)) {
    }
  }

  double lo_ = 1.0, hi_ = 2.0, scale_ = 20.0, log_lo_ = 0.0;
  std::size_t log_bins_ = 0;
  std::unique_ptr<std::atomic<std::uint64_t>[]> bins_;
  std::atomic<std::uint64_t> count_{0};
  std::atomic<double> sum_{0.0};
  std::atomic<double> min_{0.0};
  std::atomic<double> max_{0.0};
};

}  // namespace stagectl
