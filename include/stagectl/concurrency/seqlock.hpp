#pragma once
// A value of a few words published by one writer to any number of readers, without a lock: a
// sequence lock over atomic words. The writer never waits (real-time safe: a handful of
// release stores, no fence, no allocation); a reader copies the words and retries while a
// store ran meanwhile, so it always gets one whole value as the writer stored it. For values
// that change every cycle and are read now and then (the servo's last values for `status`),
// where a triple buffer's three copies and index exchange would cost the writer more.
//
// Thread contract: store() from one thread at a time; load() from any thread.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace stagectl {

template <typename T>
class SeqlockCell {
  static_assert(std::is_trivially_copyable_v<T>, "SeqlockCell holds plain values");
  static constexpr std::size_t kWords =
      (sizeof(T) + sizeof(std::uint64_t) - 1) / sizeof(std::uint64_t);

 public:
  SeqlockCell() noexcept { store(T{}); }

  // The writer. Real-time safe.
  void store(const T& value) noexcept {
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), &value, sizeof(T));
    const std::uint64_t sequence = sequence_.load(std::memory_order_relaxed);
    sequence_.store(sequence + 1, std::memory_order_relaxed);  // odd: a store is running
    // Each word's store is a release: a reader that sees a new word (its acquire load) also
    // sees the odd sequence stored before it, and retries. No fence: ThreadSanitizer does not
    // model std::atomic_thread_fence (GCC refuses it under -fsanitize=thread), and on x86 a
    // release store is the same plain store as a relaxed one (Boehm, "Can seqlocks get along
    // with programming language memory models?", 2012, the acquire/release variant).
    for (std::size_t i = 0; i < kWords; ++i) words_[i].store(words[i], std::memory_order_release);
    sequence_.store(sequence + 2, std::memory_order_release);
  }

  // Any thread: the last value stored, whole. Spins while the writer is inside store() (a few
  // stores long).
  T load() const noexcept {
    std::array<std::uint64_t, kWords> words{};
    while (true) {
      const std::uint64_t before = sequence_.load(std::memory_order_acquire);
      if ((before & 1U) != 0) continue;
      // Acquire loads: the sequence's second reading cannot move before them.
      for (std::size_t i = 0; i < kWords; ++i) words[i] = words_[i].load(std::memory_order_acquire);
      if (sequence_.load(std::memory_order_relaxed) == before) break;
    }
    T value;
    std::memcpy(static_cast<void*>(&value), words.data(), sizeof(T));
    return value;
  }

 private:
  std::atomic<std::uint64_t> sequence_{0};
  std::array<std::atomic<std::uint64_t>, kWords> words_{};
};

}  // namespace stagectl
