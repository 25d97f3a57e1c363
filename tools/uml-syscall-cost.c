// What one system call costs, by kind, and a two-process lockstep round trip over vcan0 three
// ways (docs/vcan-harness.md, "Where a lockstep cycle's time goes"). Run inside UML:
//   cc -O2 -o /tmp/uml-syscall-cost tools/uml-syscall-cost.c
//   tools/uml-run -- /tmp/uml-syscall-cost 3000
#define _GNU_SOURCE
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <sched.h>
#include <signal.h>
#include <linux/futex.h>

static long long now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1000000000LL + t.tv_nsec; }
static int sock(unsigned id, int nonblock) {
  int s = socket(PF_CAN, SOCK_RAW | (nonblock ? SOCK_NONBLOCK : 0), CAN_RAW);
  int on = 1; setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on);
  struct can_filter f = {id, CAN_EFF_MASK}; setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, &f, sizeof f);
  setsockopt(s, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
  struct ifreq ifr; strcpy(ifr.ifr_name, "vcan0"); ioctl(s, SIOCGIFINDEX, &ifr);
  struct sockaddr_can a = {0}; a.can_family = AF_CAN; a.can_ifindex = ifr.ifr_ifindex;
  bind(s, (struct sockaddr*)&a, sizeof a); return s;
}
static unsigned char cbuf[128];
static int rx(int s, int flags) {
  struct canfd_frame f; struct iovec iov = {&f, sizeof f}; struct msghdr m = {0};
  m.msg_iov = &iov; m.msg_iovlen = 1; m.msg_control = cbuf; m.msg_controllen = sizeof cbuf;
  return (int)recvmsg(s, &m, flags);
}
static int tx(int s, unsigned id, unsigned seq) {
  struct canfd_frame f = {0}; f.can_id = id; f.len = 8; f.flags = CANFD_BRS; f.data[0] = (unsigned char)seq;
  return (int)send(s, &f, sizeof f, MSG_DONTWAIT);
}
#define BENCH(name, n, body) do { long long t0 = now(); for (int i = 0; i < (n); ++i) { body; } \
  long long t1 = now(); printf("%-44s %8.1f us/call\n", name, (t1 - t0) / 1e3 / (n)); } while (0)

int main(int argc, char** argv) {
  int n = argc > 1 ? atoi(argv[1]) : 2000;
  int a = sock(0x181, 1), b = sock(0x201, 1);
  struct timespec ts;
  BENCH("getppid (trivial syscall)", n, getppid());
  BENCH("clock_gettime(CLOCK_MONOTONIC)", n, clock_gettime(CLOCK_MONOTONIC, &ts));
  BENCH("recvmsg, empty queue (EAGAIN)", n, rx(a, MSG_DONTWAIT));
  struct pollfd p = {a, POLLIN, 0};
  struct timespec zero = {0, 0};
  BENCH("ppoll, timeout 0, nothing queued", n, ppoll(&p, 1, &zero, NULL));
  BENCH("send CAN FD frame, no receiver", n, tx(a, 0x300, i));
  BENCH("send + recvmsg (own other socket)", n, (tx(b, 0x181, i), rx(a, MSG_DONTWAIT)));
  BENCH("send + ppoll + recvmsg (own other socket)", n, (tx(b, 0x181, i), ppoll(&p, 1, &zero, NULL), rx(a, MSG_DONTWAIT)));
  int fw = 0;
  BENCH("futex wake, no waiter", n, syscall(SYS_futex, &fw, FUTEX_WAKE_PRIVATE, 1, NULL, NULL, 0));
  struct timespec d = {0, 50000};
  BENCH("clock_nanosleep 50 us (relative)", n / 10, clock_nanosleep(CLOCK_MONOTONIC, 0, &d, NULL));
  struct timespec d1 = {0, 1000};
  BENCH("clock_nanosleep 1 us (relative)", n / 10, clock_nanosleep(CLOCK_MONOTONIC, 0, &d1, NULL));
  BENCH("sched_yield (alone)", n, sched_yield());
  // Two processes in lockstep: blocking recvmsg, and ppoll + recvmsg.
  for (int mode = 0; mode < 3; ++mode) {
    int pa = sock(0x181, mode != 0), pb = sock(0x201, mode != 0);
    pid_t c = fork();
    if (c == 0) {
      struct pollfd q = {pa, POLLIN, 0};
      struct timespec tmo = {1, 0};
      for (;;) {
        if (mode == 2) ppoll(&q, 1, &tmo, NULL);
        if (mode == 1) { if (rx(pa, MSG_DONTWAIT) < 0) { ppoll(&q, 1, &tmo, NULL); } else goto got; }
        if (rx(pa, mode == 0 ? 0 : MSG_DONTWAIT) < 0) _exit(0);
      got:
        tx(pa, 0x201, 0);
      }
    }
    struct pollfd q = {pb, POLLIN, 0};
    struct timespec tmo = {1, 0};
    tx(pb, 0x181, 0); rx(pb, 0);
    const char* names[] = {"2 processes: blocking recvmsg + send", "2 proc: try recvmsg, ppoll, recvmsg, send", "2 proc: ppoll + recvmsg + send"};
    long long t0 = now();
    for (int i = 0; i < n; ++i) {
      tx(pb, 0x181, i);
      if (mode == 2) ppoll(&q, 1, &tmo, NULL);
      if (mode == 1) { if (rx(pb, MSG_DONTWAIT) < 0) ppoll(&q, 1, &tmo, NULL); else continue; }
      rx(pb, mode == 0 ? 0 : MSG_DONTWAIT);
    }
    long long t1 = now();
    printf("%-44s %8.1f us/round trip (%.0f /s)\n", names[mode], (t1 - t0) / 1e3 / n, n / ((t1 - t0) / 1e9));
    kill(c, 9); waitpid(c, NULL, 0); close(pa); close(pb);
  }
  return 0;
}
