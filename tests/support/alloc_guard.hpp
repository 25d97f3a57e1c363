#pragma once
// Counts the heap allocations made while a guard is alive: the tool of every test that proves a
// path allocates nothing (the loop's cycle, the plant's step, the learner's step, schedule
// sampling). Seen: malloc, calloc, realloc, posix_memalign, aligned_alloc, memalign, valloc,
// pvalloc, and every form of operator new (plain, array, aligned, nothrow), which allocate
// through them; Eigen's dynamic matrices call malloc or its aligned variants directly, so a
// guard that hooked operator new alone would miss them.
//
// Mechanism (alloc_guard.cpp, chosen at compile time):
//  - plain build: this library defines the C allocation functions and operator new/delete. An
//    executable's definitions interpose glibc's for every caller, shared libraries included; they
//    count and forward to glibc's own entry points (__libc_malloc, ...), so no dlsym lookup is
//    needed while the process bootstraps its allocator.
//  - ASan or TSan: the sanitizer runtime already intercepts those functions and owns the heap
//    (defining malloc here would clash with its interceptors), so the library registers a hook
//    with __sanitizer_install_malloc_and_free_hooks at static initialisation, before any thread
//    starts; the sanitizer's allocator calls it for every allocation, operator new included.
//
// Thread contract: by default a guard counts only what the thread that created it allocates
// (thread-local arming), and it must be created, read and stopped on that thread; allocations of
// other threads do not count. AllocGuard(AllocGuard::Threads::kAll) counts every thread's
// allocations while it is armed. Guards nest; each counts from its own construction. Arming,
// counting and reading allocate nothing.

#include <cstdint>

namespace stagectl::test_support {

class AllocGuard {
 public:
  enum class Threads { kThisThread, kAll };

  explicit AllocGuard(Threads threads = Threads::kThisThread) noexcept;
  ~AllocGuard();
  AllocGuard(const AllocGuard&) = delete;
  AllocGuard& operator=(const AllocGuard&) = delete;

  // Allocations (and bytes requested) seen since construction; frozen by stop().
  std::uint64_t count() const noexcept;
  std::uint64_t bytes() const noexcept;
  // Disarms the guard and returns count(). Idempotent; the destructor stops a running guard.
  std::uint64_t stop() noexcept;

 private:
  Threads threads_;
  bool armed_ = true;
  std::uint64_t start_count_ = 0;
  std::uint64_t start_bytes_ = 0;
  std::uint64_t final_count_ = 0;
  std::uint64_t final_bytes_ = 0;
};

// "glibc interposition" or "sanitizer allocator hook": the mechanism compiled in.
const char* alloc_guard_mechanism() noexcept;

}  // namespace stagectl::test_support
