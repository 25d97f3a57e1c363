#pragma once
// The servo seen by an operator: the following error e and the force u of the closed cycles,
// summed per block of a fixed number of closed cycles (the loop's side), and any run of
// consecutive blocks merged into a window's RMS and peak (the reader's side). The loop keeps
// the block it fills and hands over each one it completes; readers choose their own windows
// over the blocks, so several watchers never disturb each other or the loop.
//
// Thread contract: plain values. ServoBlockAccumulator::add is real-time safe (no allocation).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace stagectl {

// Closed cycles [index·n, index·n + cycles) of the run, n the block length.
struct ServoBlock {
  std::uint64_t index = 0;
  std::uint64_t cycles = 0;
  double sum_error_sq = 0.0;  // Σ e² [m²]
  double sum_force_sq = 0.0;  // Σ u² [N²]
  double peak_error = 0.0;    // max |e| [m]
  double peak_force = 0.0;    // max |u| [N]
};

// A window's statistics; all 0 when it holds no closed cycle.
struct ServoWindowStats {
  std::uint64_t cycles = 0;
  double error_rms = 0.0;
  double error_peak = 0.0;
  double force_rms = 0.0;
  double force_peak = 0.0;
};

// `block` added to `window`: counts and squares summed, peaks the larger (the index is the
// window's first block's, set by the caller).
inline void merge_block(ServoBlock& window, const ServoBlock& block) noexcept {
  window.cycles += block.cycles;
  window.sum_error_sq += block.sum_error_sq;
  window.sum_force_sq += block.sum_force_sq;
  window.peak_error = std::max(window.peak_error, block.peak_error);
  window.peak_force = std::max(window.peak_force, block.peak_force);
}

inline ServoWindowStats window_stats(const ServoBlock& window) noexcept {
  ServoWindowStats s;
  s.cycles = window.cycles;
  if (window.cycles == 0) return s;
  const auto n = static_cast<double>(window.cycles);
  s.error_rms = std::sqrt(window.sum_error_sq / n);
  s.force_rms = std::sqrt(window.sum_force_sq / n);
  s.error_peak = window.peak_error;
  s.force_peak = window.peak_force;
  return s;
}

class ServoBlockAccumulator {
 public:
  // block_cycles ≥ 1 (a smaller value is taken as 1).
  explicit ServoBlockAccumulator(std::uint64_t block_cycles = 1) noexcept
      : block_cycles_(std::max<std::uint64_t>(1, block_cycles)) {}

  // One closed cycle's e [m] and u [N]. True when it completed the block: completed() then
  // holds it, and current() is the next one, empty. Non-finite values count as infinitely
  // large peaks and leave the sums alone (a window's RMS stays a number; its peak says it).
  bool add(double error, double force) noexcept {
    const double e = std::abs(error);
    const double u = std::abs(force);
    if (std::isfinite(e)) {
      current_.sum_error_sq += e * e;
    }
    if (std::isfinite(u)) {
      current_.sum_force_sq += u * u;
    }
    current_.peak_error = std::max(current_.peak_error, std::isnan(e) ? kInfinity : e);
    current_.peak_force = std::max(current_.peak_force, std::isnan(u) ? kInfinity : u);
    if (++current_.cycles < block_cycles_) return false;
    completed_ = current_;
    current_ = ServoBlock{};
    current_.index = completed_.index + 1;
    return true;
  }

  const ServoBlock& current() const noexcept { return current_; }
  const ServoBlock& completed() const noexcept { return completed_; }
  std::uint64_t block_cycles() const noexcept { return block_cycles_; }

 private:
  static constexpr double kInfinity = std::numeric_limits<double>::infinity();
  std::uint64_t block_cycles_;
  ServoBlock current_{};
  ServoBlock completed_{};
};

}  // namespace stagectl
