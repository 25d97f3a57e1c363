#pragma once
// A seqlock for snapshots that a single writer updates often and readers copy rarely (status
// from the real-time loop to the supervisor thread). The payload is held as atomic 64-bit
// words, so a torn read is detected by the sequence check without a C++ data race. The
// ordering is carried by release stores / acquire loads of the words themselves rather than by
// std::atomic_thread_fence, which ThreadSanitizer does not model (GCC refuses it with -Wtsan).
// Thread contract: one writer (any thread, wait-free: rt_write is real-time safe); any number
// of readers. read() retries until it gets a consistent copy, so it belongs on a thread that
// may wait (from_non_rt); try_read() gives up after a bounded number of attempts and is the
// only read a real-time thread may use. No allocation, no locks, no system calls.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace stagectl {

template <typename T>
class Seqlock {
  static_assert(std::is_trivially_copyable_v<T>, "seqlock payloads are copied bytewise");
  static constexpr std::size_t kWords = (sizeof(T) + 7) / 8;

 public:
  Seqlock() { rt_write(T{}); }
  explicit Seqlock(const T& initial) { rt_write(initial); }

  // Writer: wait-free.
  void rt_write(const T& value) noexcept {
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), &value, sizeof(T));
    const std::uint64_t seq = sequence_.load(std::memory_order_relaxed);
    sequence_.store(seq + 1, std::memory_order_relaxed);  // odd: write in progress
    // Release stores: a reader that sees a new word also sees the odd sequence before it.
    for (std::size_t i = 0; i < kWords; ++i) words_[i].store(words[i], std::memory_order_release);
    sequence_.store(seq + 2, std::memory_order_release);  // even: consistent
  }

  // Reader, bounded: false when no consistent copy was obtained in max_attempts.
  bool try_read(T& out, int max_attempts = 4) const noexcept {
    for (int attempt = 0; attempt < max_attempts; ++attempt) {
      const std::uint64_t before = sequence_.load(std::memory_order_acquire);
      if (before & 1u) continue;
      std::array<std::uint64_t, kWords> words{};
      // Acquire loads: the second sequence load cannot move before them.
      for (std::size_t i = 0; i < kWords; ++i) words[i] = words_[i].load(std::memory_order_acquire);
      if (sequence_.load(std::memory_order_acquire) == before) {
        std::memcpy(&out, words.data(), sizeof(T));
        return true;
      }
    }
    return false;
  }

  // Reader, retrying until consistent (from_non_rt only: spins while the writer writes).
  T read() const noexcept {
    T out{};
    while (!try_read(out, 1 << 16)) {
    }
    return out;
  }

  std::uint64_t writes() const noexcept { return sequence_.load(std::memory_order_relaxed) / 2; }

 private:
  std::atomic<std::uint64_t> sequence_{0};
  std::array<std::atomic<std::uint64_t>, kWords> words_{};
};

}  // namespace stagectl
