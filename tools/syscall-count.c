// LD_PRELOAD counter of the libc calls that become system calls on the lockstep path (under
// User-Mode Linux every one is trapped, clock_gettime included: docs/vcan-harness.md). Counts
// per thread (up to 64; the name is taken at the thread's 2000th call), written at exit to
// $SYSCALL_COUNT_OUT (appended). Calls glibc makes internally (its own futex waits) are not seen.
// Build and use:
//   cc -O2 -shared -fPIC -o /tmp/syscall-count.so tools/syscall-count.c -ldl -lpthread
//   LD_PRELOAD=/tmp/syscall-count.so SYSCALL_COUNT_OUT=/tmp/counts.txt stagectld ...
#define _GNU_SOURCE
#include <dlfcn.h>
#include <poll.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

enum { C_CLOCK, C_NANOSLEEP, C_PPOLL, C_POLL, C_SELECT, C_RECVMSG, C_RECV, C_READ, C_WRITE, C_SEND, C_SYSCALL_FUTEX, C_SYSCALL_OTHER, C_N };
static const char* names[C_N] = {"clock_gettime", "clock_nanosleep/nanosleep", "ppoll", "poll", "select/pselect", "recvmsg", "recv/recvfrom", "read", "write", "send/sendto/sendmsg", "futex(syscall)", "syscall(other)"};
struct slot { long tid; char name[16]; unsigned long long n[C_N]; };
static struct slot slots[64];
static __thread struct slot* mine;
static __thread unsigned long long calls;
static struct slot* me(void) {
  if (!mine) {
    long tid = syscall(SYS_gettid);
    for (int i = 0; i < 64; ++i) {
      long z = 0;
      if (__atomic_compare_exchange_n(&slots[i].tid, &z, tid, 0, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) { mine = &slots[i]; break; }
    }
    if (!mine) mine = &slots[63];
  }
  if (++calls == 2000) pthread_getname_np(pthread_self(), mine->name, sizeof mine->name);
  return mine;
}
#define COUNT(c) __atomic_fetch_add(&me()->n[c], 1, __ATOMIC_RELAXED)
#define REAL(ret, name, ...) static ret (*real_##name)(__VA_ARGS__); if (!real_##name) real_##name = dlsym(RTLD_NEXT, #name)

int clock_gettime(clockid_t c, struct timespec* t) { REAL(int, clock_gettime, clockid_t, struct timespec*); COUNT(C_CLOCK); return real_clock_gettime(c, t); }
int clock_nanosleep(clockid_t c, int f, const struct timespec* r, struct timespec* rem) { REAL(int, clock_nanosleep, clockid_t, int, const struct timespec*, struct timespec*); COUNT(C_NANOSLEEP); return real_clock_nanosleep(c, f, r, rem); }
int nanosleep(const struct timespec* r, struct timespec* rem) { REAL(int, nanosleep, const struct timespec*, struct timespec*); COUNT(C_NANOSLEEP); return real_nanosleep(r, rem); }
int ppoll(struct pollfd* p, nfds_t n, const struct timespec* t, const sigset_t* s) { REAL(int, ppoll, struct pollfd*, nfds_t, const struct timespec*, const sigset_t*); COUNT(C_PPOLL); return real_ppoll(p, n, t, s); }
int poll(struct pollfd* p, nfds_t n, int t) { REAL(int, poll, struct pollfd*, nfds_t, int); COUNT(C_POLL); return real_poll(p, n, t); }
int select(int n, fd_set* r, fd_set* w, fd_set* e, struct timeval* t) { REAL(int, select, int, fd_set*, fd_set*, fd_set*, struct timeval*); COUNT(C_SELECT); return real_select(n, r, w, e, t); }
int pselect(int n, fd_set* r, fd_set* w, fd_set* e, const struct timespec* t, const sigset_t* s) { REAL(int, pselect, int, fd_set*, fd_set*, fd_set*, const struct timespec*, const sigset_t*); COUNT(C_SELECT); return real_pselect(n, r, w, e, t, s); }
ssize_t recvmsg(int s, struct msghdr* m, int f) { REAL(ssize_t, recvmsg, int, struct msghdr*, int); COUNT(C_RECVMSG); return real_recvmsg(s, m, f); }
ssize_t recv(int s, void* b, size_t l, int f) { REAL(ssize_t, recv, int, void*, size_t, int); COUNT(C_RECV); return real_recv(s, b, l, f); }
ssize_t recvfrom(int s, void* b, size_t l, int f, struct sockaddr* a, socklen_t* al) { REAL(ssize_t, recvfrom, int, void*, size_t, int, struct sockaddr*, socklen_t*); COUNT(C_RECV); return real_recvfrom(s, b, l, f, a, al); }
ssize_t read(int fd, void* b, size_t l) { REAL(ssize_t, read, int, void*, size_t); COUNT(C_READ); return real_read(fd, b, l); }
ssize_t write(int fd, const void* b, size_t l) { REAL(ssize_t, write, int, const void*, size_t); COUNT(C_WRITE); return real_write(fd, b, l); }
ssize_t send(int s, const void* b, size_t l, int f) { REAL(ssize_t, send, int, const void*, size_t, int); COUNT(C_SEND); return real_send(s, b, l, f); }
ssize_t sendto(int s, const void* b, size_t l, int f, const struct sockaddr* a, socklen_t al) { REAL(ssize_t, sendto, int, const void*, size_t, int, const struct sockaddr*, socklen_t); COUNT(C_SEND); return real_sendto(s, b, l, f, a, al); }
ssize_t sendmsg(int s, const struct msghdr* m, int f) { REAL(ssize_t, sendmsg, int, const struct msghdr*, int); COUNT(C_SEND); return real_sendmsg(s, m, f); }
long syscall(long nr, ...) {
  va_list ap; va_start(ap, nr); long a[6]; for (int i = 0; i < 6; ++i) a[i] = va_arg(ap, long); va_end(ap);
  REAL(long, syscall, long, ...);
  if (nr != SYS_gettid) COUNT(nr == SYS_futex ? C_SYSCALL_FUTEX : C_SYSCALL_OTHER);
  return real_syscall(nr, a[0], a[1], a[2], a[3], a[4], a[5]);
}
__attribute__((destructor)) static void dump(void) {
  const char* out = getenv("SYSCALL_COUNT_OUT");
  if (!out) return;
  FILE* f = fopen(out, "a");
  if (!f) return;
  char comm[64] = "?"; FILE* c = fopen("/proc/self/comm", "r"); if (c) { if (fgets(comm, sizeof comm, c)) comm[strcspn(comm, "\n")] = 0; fclose(c); }
  for (int i = 0; i < 64; ++i) {
    if (!slots[i].tid) continue;
    fprintf(f, "%s pid %d tid %ld thread %s:", comm, getpid(), slots[i].tid, slots[i].name[0] ? slots[i].name : "-");
    for (int k = 0; k < C_N; ++k) if (slots[i].n[k]) fprintf(f, " %s=%llu", names[k], slots[i].n[k]);
    fprintf(f, "\n");
  }
  fclose(f);
}
