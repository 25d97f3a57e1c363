#pragma once
// Lock-free, wait-free publication of a value from one writer to one reader: a triple buffer.
// Used for θ: the learning thread (from_non_rt) publishes, the real-time loop (from_rt) reads.
// Why not a seqlock: a seqlock reader retries while the writer is mid-write; if the writer is
// a lower-priority thread preempted on the reader's CPU, a SCHED_FIFO reader would spin
// forever. Here both sides finish in a bounded number of steps whatever the other does.
// Thread contract: one writer thread, one reader thread. No allocation (the three slots are
// members), no locks, no system calls, no exceptions.

#include <array>
#include <atomic>
#include <cstdint>
#include <type_traits>

namespace stagectl {

template <typename T>
class TripleBuffer {
  static_assert(std::is_trivially_copyable_v<T>, "published values are copied by value");

 public:
  TripleBuffer() = default;
  explicit TripleBuffer(const T& initial) {
    for (auto& slot : slots_) slot = initial;
  }

  // Writer (from_non_rt): publish a new value; the reader sees it at its next rt_read.
  void publish(const T& value) noexcept {
    slots_[write_] = value;
    // Hand the written slot over as the "latest" and take the previous latest as ours.
    const std::uint8_t previous =
        latest_.exchange(static_cast<std::uint8_t>(write_ | kFreshBit), std::memory_order_acq_rel);
    write_ = previous & kIndexMask;
    publications_.fetch_add(1, std::memory_order_relaxed);
  }

  // Reader (from_rt): the newest published value (or the initial one). Returns true when it is
  // newer than the previous rt_read.
  bool rt_read(T& out) noexcept {
    bool fresh = false;
    if (latest_.load(std::memory_order_relaxed) & kFreshBit) {
      const std::uint8_t previous = latest_.exchange(read_, std::memory_order_acq_rel);
      read_ = previous & kIndexMask;
      fresh = true;
    }
    out = slots_[read_];
    return fresh;
  }

  std::uint64_t publications() const noexcept {
    return publications_.load(std::memory_order_relaxed);
  }

 private:
  static constexpr std::uint8_t kFreshBit = 0x4;
  static constexpr std::uint8_t kIndexMask = 0x3;
  std::array<T, 3> slots_{};
  std::uint8_t write_ = 0;               // writer-owned slot
  std::uint8_t read_ = 1;                // reader-owned slot
  std::atomic<std::uint8_t> latest_{2};  // the third slot and the fresh flag
  std::atomic<std::uint64_t> publications_{0};
};

}  // namespace stagectl
