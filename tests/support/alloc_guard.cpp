// The allocation guard of alloc_guard.hpp: the counters, and the two ways allocations reach
// them (glibc interposition in the plain build, the sanitizer allocator hook under ASan/TSan).

#include "alloc_guard.hpp"

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define STAGECTL_ALLOC_GUARD_SANITIZER 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define STAGECTL_ALLOC_GUARD_SANITIZER 1
#endif
#endif
#ifndef STAGECTL_ALLOC_GUARD_SANITIZER
#define STAGECTL_ALLOC_GUARD_SANITIZER 0
#endif
#if defined(__SANITIZE_THREAD__)
#define STAGECTL_ALLOC_GUARD_TSAN 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define STAGECTL_ALLOC_GUARD_TSAN 1
#endif
#endif
#ifndef STAGECTL_ALLOC_GUARD_TSAN
#define STAGECTL_ALLOC_GUARD_TSAN 0
#endif

#if STAGECTL_ALLOC_GUARD_SANITIZER
#if __has_include(<sanitizer/allocator_interface.h>)
#include <sanitizer/allocator_interface.h>
#else
// GCC ships no allocator_interface.h; the runtimes of both compilers export this function
// (compiler-rt, sanitizer_common/sanitizer_interface_internal.h).
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*,
                                                                             std::size_t),
                                                         void (*free_hook)(const volatile void*));
#endif
#endif

namespace stagectl::test_support {
namespace {

// Plain thread-local integers: constant-initialised, so reaching them from inside malloc needs no
// TLS initialiser and no allocation (the executable's static TLS block, local-exec access).
constinit thread_local int t_armed = 0;
constinit thread_local std::uint64_t t_count = 0;
constinit thread_local std::uint64_t t_bytes = 0;
#if STAGECTL_ALLOC_GUARD_SANITIZER
// Set while a wrapper below has counted an allocation and calls on into the sanitizer, so that a
// runtime that also runs the hook for it does not count it twice.
constinit thread_local bool t_counted_by_wrapper = false;
#endif
constinit std::atomic<int> g_all_armed{0};
constinit std::atomic<std::uint64_t> g_all_count{0};
constinit std::atomic<std::uint64_t> g_all_bytes{0};

// Called for every allocation, from inside the allocator: must not allocate, lock or throw.
void note_allocation(std::size_t size) noexcept {
  if (t_armed > 0) {
    ++t_count;
    t_bytes += size;
  }
  if (g_all_armed.load(std::memory_order_relaxed) > 0) {
    g_all_count.fetch_add(1, std::memory_order_relaxed);
    g_all_bytes.fetch_add(size, std::memory_order_relaxed);
  }
}

#if STAGECTL_ALLOC_GUARD_SANITIZER
void on_sanitizer_malloc(const volatile void*, std::size_t size) {
  if (!t_counted_by_wrapper) note_allocation(size);
}
void on_sanitizer_free(const volatile void*) {}

// The hooks must be installed before other threads start (the runtime's contract): at static
// initialisation of the test program, which links this file because it uses AllocGuard.
const bool g_hooks_installed =
    __sanitizer_install_malloc_and_free_hooks(on_sanitizer_malloc, on_sanitizer_free) != 0;
#endif

#if STAGECTL_ALLOC_GUARD_TSAN
// TSan's runtime (GCC 12's libtsan, LLVM 14) runs the allocator hooks for malloc, calloc,
// realloc and operator new, but not for posix_memalign, aligned_alloc, memalign, valloc and
// pvalloc. Those five are defined below: count, then call TSan's interceptor by its own name
// (__interceptor_*; the plain names are weak aliases of it in both the shared GCC runtime and
// the static LLVM one, so the definitions here take precedence over them).
template <typename Function, typename... Args>
auto counted_call(Function next, std::size_t size, Args... args) noexcept {
  if (next == nullptr) std::abort();  // a runtime without the interceptor: cannot forward
  note_allocation(size);
  t_counted_by_wrapper = true;
  auto result = next(args...);
  t_counted_by_wrapper = false;
  return result;
}
#endif

}  // namespace

AllocGuard::AllocGuard(Threads threads) noexcept : threads_(threads) {
#if STAGECTL_ALLOC_GUARD_SANITIZER
  // A guard that cannot see allocations would let every no-allocation test pass vacuously.
  if (!g_hooks_installed) std::abort();
#endif
  if (threads_ == Threads::kAll) {
    start_count_ = g_all_count.load(std::memory_order_relaxed);
    start_bytes_ = g_all_bytes.load(std::memory_order_relaxed);
    g_all_armed.fetch_add(1, std::memory_order_seq_cst);
  } else {
    start_count_ = t_count;
    start_bytes_ = t_bytes;
    ++t_armed;
  }
}

AllocGuard::~AllocGuard() {
  stop();
}

std::uint64_t AllocGuard::count() const noexcept {
  if (!armed_) return final_count_;
  return (threads_ == Threads::kAll ? g_all_count.load(std::memory_order_relaxed) : t_count) -
         start_count_;
}

std::uint64_t AllocGuard::bytes() const noexcept {
  if (!armed_) return final_bytes_;
  return (threads_ == Threads::kAll ? g_all_bytes.load(std::memory_order_relaxed) : t_bytes) -
         start_bytes_;
}

std::uint64_t AllocGuard::stop() noexcept {
  if (armed_) {
    if (threads_ == Threads::kAll) {
      g_all_armed.fetch_sub(1, std::memory_order_seq_cst);
    } else {
      --t_armed;
    }
    final_count_ = count();
    final_bytes_ = bytes();
    armed_ = false;
  }
  return final_count_;
}

const char* alloc_guard_mechanism() noexcept {
  return STAGECTL_ALLOC_GUARD_SANITIZER ? "sanitizer allocator hook" : "glibc interposition";
}

}  // namespace stagectl::test_support

#if STAGECTL_ALLOC_GUARD_TSAN
using stagectl::test_support::counted_call;

extern "C" {
__attribute__((weak)) int __interceptor_posix_memalign(void**, std::size_t, std::size_t);
__attribute__((weak)) void* __interceptor_aligned_alloc(std::size_t, std::size_t);
__attribute__((weak)) void* __interceptor_memalign(std::size_t, std::size_t);
__attribute__((weak)) void* __interceptor_valloc(std::size_t);
__attribute__((weak)) void* __interceptor_pvalloc(std::size_t);

int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
  return counted_call(&__interceptor_posix_memalign, size, out, alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  return counted_call(&__interceptor_aligned_alloc, size, alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  return counted_call(&__interceptor_memalign, size, alignment, size);
}
void* valloc(std::size_t size) noexcept {
  return counted_call(&__interceptor_valloc, size, size);
}
void* pvalloc(std::size_t size) noexcept {
  return counted_call(&__interceptor_pvalloc, size, size);
}
}
#endif

#if !STAGECTL_ALLOC_GUARD_SANITIZER
// ---- Plain build: the executable's allocation functions ----------------------------------------
// Each counts once and forwards to glibc's allocator through its exported __libc_* entry points.
// free() stays glibc's own (every block here comes from glibc's heap).

extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* pointer, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void* __libc_valloc(std::size_t size);
void* __libc_pvalloc(std::size_t size);
}

namespace {

using stagectl::test_support::note_allocation;

bool valid_posix_alignment(std::size_t alignment) noexcept {
  return alignment >= sizeof(void*) && alignment % sizeof(void*) == 0 &&
         (alignment & (alignment - 1)) == 0;
}

void* counted_malloc(std::size_t size) noexcept {
  note_allocation(size);
  return __libc_malloc(size);
}

void* counted_memalign(std::size_t alignment, std::size_t size) noexcept {
  note_allocation(size);
  return __libc_memalign(alignment, size);
}

// operator new: retry through the new-handler, throw std::bad_alloc when there is none.
void* new_or_throw(std::size_t size, std::size_t alignment) {
  if (size == 0) size = 1;
  for (;;) {
    void* p = alignment > alignof(std::max_align_t) ? counted_memalign(alignment, size)
                                                    : counted_malloc(size);
    if (p != nullptr) return p;
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) throw std::bad_alloc();
    handler();
  }
}

void* new_or_null(std::size_t size, std::size_t alignment) noexcept {
  try {
    return new_or_throw(size, alignment);
  } catch (...) {
    return nullptr;
  }
}

}  // namespace

extern "C" {
void* malloc(std::size_t size) noexcept {
  return counted_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  note_allocation(count * size);
  return __libc_calloc(count, size);
}
void* realloc(void* pointer, std::size_t size) noexcept {
  note_allocation(size);
  return __libc_realloc(pointer, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
  if (!valid_posix_alignment(alignment)) return EINVAL;
  void* p = counted_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  return counted_memalign(alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  return counted_memalign(alignment, size);
}
void* valloc(std::size_t size) noexcept {
  note_allocation(size);
  return __libc_valloc(size);
}
void* pvalloc(std::size_t size) noexcept {
  note_allocation(size);
  return __libc_pvalloc(size);
}
}

// Every replaceable operator new, counted once (here, not again in malloc), and the matching
// deletes: the blocks are glibc's, so std::free releases them.
void* operator new(std::size_t size) {
  return new_or_throw(size, 0);
}
void* operator new[](std::size_t size) {
  return new_or_throw(size, 0);
}
void* operator new(std::size_t size, std::align_val_t alignment) {
  return new_or_throw(size, static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return new_or_throw(size, static_cast<std::size_t>(alignment));
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  return new_or_null(size, 0);
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  return new_or_null(size, 0);
}
void* operator new(std::size_t size, std::align_val_t alignment, const std::nothrow_t&) noexcept {
  return new_or_null(size, static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment, const std::nothrow_t&) noexcept {
  return new_or_null(size, static_cast<std::size_t>(alignment));
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete(void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
void operator delete[](void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  std::free(p);
}
#endif
