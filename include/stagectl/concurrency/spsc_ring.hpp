#pragma once
// A bounded single-producer single-consumer ring (lock-free, wait-free on both sides).
// Thread contract: exactly one producer thread calls rt_push (from_rt: the real-time loop),
// exactly one consumer thread calls pop (from_non_rt: the learning thread). The storage is
// allocated once in the constructor; rt_push and pop never allocate, lock, block or throw.
// A push into a full ring is refused and counted (overflows()); the consumer compares the
// overflow count between pops to learn that it missed samples.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace stagectl {

// 64 bytes: the cache line on every x86-64 and most ARMv8 parts; a constant rather than
// std::hardware_destructive_interference_size, which GCC warns is ABI-unstable.
inline constexpr std::size_t kCacheLine = 64;

template <typename T>
class SpscRing {
  static_assert(std::is_trivially_copyable_v<T>, "ring elements are copied by value");

 public:
  // capacity: the number of elements the ring holds; rounded up to a power of two.
  explicit SpscRing(std::size_t capacity) {
    if (capacity == 0 || capacity > (std::size_t{1} << 30)) {
      throw std::invalid_argument("SpscRing: capacity must be in [1, 2^30], got " +
                                  std::to_string(capacity));
    }
    std::size_t size = 1;
    while (size < capacity) size <<= 1;
    mask_ = size - 1;
    slots_ = std::make_unique<T[]>(size);
  }

  std::size_t capacity() const { return mask_ + 1; }

  // from_rt (producer). False, and the overflow counted, when the ring is full.
  bool rt_push(const T& value) noexcept {
    const std::uint64_t head = head_.load(std::memory_order_relaxed);
    if (head - cached_tail_ > mask_) {
      cached_tail_ = tail_.load(std::memory_order_acquire);
      if (head - cached_tail_ > mask_) {
        overflows_.fetch_add(1, std::memory_order_relaxed);
        return false;
      }
    }
    slots_[static_cast<std::size_t>(head) & mask_] = value;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  // from_non_rt (consumer). False when the ring is empty.
  bool pop(T& out) noexcept {
    const std::uint64_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == cached_head_) {
      cached_head_ = head_.load(std::memory_order_acquire);
      if (tail == cached_head_) return false;
    }
    out = slots_[static_cast<std::size_t>(tail) & mask_];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  // Any thread: approximate occupancy and the pushes refused so far.
  std::size_t size_approx() const noexcept {
    const std::uint64_t head = head_.load(std::memory_order_acquire);
    const std::uint64_t tail = tail_.load(std::memory_order_acquire);
    return static_cast<std::size_t>(head - tail);
  }
  std::uint64_t overflows() const noexcept { return overflows_.load(std::memory_order_relaxed); }
  std::uint64_t pushed() const noexcept { return head_.load(std::memory_order_relaxed); }

 private:
  // Producer-owned and consumer-owned indices on separate cache lines (no false sharing).
  alignas(kCacheLine) std::atomic<std::uint64_t> head_{0};
  std::uint64_t cached_tail_ = 0;  // producer's copy of tail_
  std::atomic<std::uint64_t> overflows_{0};
  alignas(kCacheLine) std::atomic<std::uint64_t> tail_{0};
  std::uint64_t cached_head_ = 0;  // consumer's copy of head_
  alignas(kCacheLine) std::size_t mask_ = 0;
  std::unique_ptr<T[]> slots_;
};

}  // namespace stagectl
