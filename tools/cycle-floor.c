// The machine's floor for a short computation right after a timer wake-up: the baseline for
// stagectld's cycle compute time (wake to actuator frame handed to the socket). A thread at the
// loop's period, priority and CPU sleeps to absolute deadlines as cyclictest does, and after
// each wake-up runs a fixed amount of work whose median duration matches stagectld's compute
// median (--work-ns, calibrated at start). The work is pure user-space arithmetic on a few
// kilobytes, like the controller's step: no system call, no allocation, no lock. Whatever
// stretches it past its median is the machine (an interrupt, the hypervisor taking the vCPU),
// not the loop's code. tools/bench-loop runs it after cyclictest in each round.
//
// Build and use (tools/bench-loop does both):
//   cc -O2 -o /tmp/cycle-floor tools/cycle-floor.c
//   /tmp/cycle-floor --period-us 100 --seconds 10 --priority 80 --cpu 1 --work-ns 1600
//   (--delay-ns N: start the work N ns after the wake-up, spinning until then)
//   (--grid-phase-us P: deadlines on the grid n·period + P of CLOCK_MONOTONIC, as stagectld's
//    timer deadlines are, instead of from the start; --frame-us F, default 4000: see below)
// Where the stretches come from: a cycle whose work took more than its calibrated median + 5 µs
// counts as stretched, by the place of its deadline in a frame of F µs aligned to multiples of
// F in CLOCK_MONOTONIC ("stretch_slots", one count per period of the frame). At F = 4000, the
// period of the kernel's tick at HZ 250, which Linux fires on multiples of its period: a
// computation that lands on the tick is stretched in one slot of the frame only
// (docs/performance.md, "The machine's floor").
// Prints one JSON object: the work's and the wake-up's p50, p99, p99.9 and max in µs, the
// calibrated iteration count, and the stretched cycles (threshold, count, and by slot).
#define _GNU_SOURCE
#include <errno.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

enum { kBins = 1000000 };   // 10 ns bins up to 10 ms, then one overflow bin
enum { kMaxSlots = 1000 };  // periods per frame (--frame-us / --period-us)
static uint64_t stretch_slots[kMaxSlots];
static uint32_t work_bins[kBins + 1];
static uint32_t wake_bins[kBins + 1];
static double state[512];  // 4 KiB of filter state, as the controller's filters and basis
static volatile double sink;

static int64_t now_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

// A chain of dependent multiply-adds over the state (second-order sections, as the feedback
// filters are): the compiler can neither drop nor reorder it away.
static void work(long iterations) {
  double x = sink;
  for (long i = 0; i < iterations; ++i) {
    double* s = &state[(i * 2) & 511];
    const double y = 0.9 * s[0] - 0.2 * s[1] + 0.1 * x;
    s[1] = s[0];
    s[0] = y;
    x = y;
  }
  sink = x;
}

static void record(uint32_t* bins, int64_t ns) {
  const int64_t bin = ns < 0 ? 0 : ns / 10;
  bins[bin < kBins ? bin : kBins]++;
}

static double percentile(const uint32_t* bins, uint64_t total, double p) {
  const double need = p * (double)total;
  uint64_t seen = 0;
  for (int i = 0; i <= kBins; ++i) {
    seen += bins[i];
    if ((double)seen >= need) return i * 0.01;
  }
  return kBins * 0.01;
}

static double max_of(const uint32_t* bins) {
  for (int i = kBins; i >= 0; --i) {
    if (bins[i]) return i * 0.01;
  }
  return 0.0;
}

static int compare_i64(const void* a, const void* b) {
  const int64_t x = *(const int64_t*)a, y = *(const int64_t*)b;
  return (x > y) - (x < y);
}

// The median duration of `iterations` of work, over 2001 back-to-back runs.
static int64_t median_ns(long iterations) {
  static int64_t runs[2001];
  for (int i = 0; i < 2001; ++i) {
    const int64_t t0 = now_ns();
    work(iterations);
    runs[i] = now_ns() - t0;
  }
  qsort(runs, 2001, sizeof runs[0], compare_i64);
  return runs[1000];
}

int main(int argc, char** argv) {
  long period_us = 100, seconds = 10, priority = 0, cpu = -1, work_ns = 1600, delay_ns = 0;
  long grid_phase_us = -1, frame_us = 4000;
  for (int i = 1; i + 1 < argc; i += 2) {
    const long v = strtol(argv[i + 1], NULL, 10);
    if (!strcmp(argv[i], "--period-us"))
      period_us = v;
    else if (!strcmp(argv[i], "--seconds"))
      seconds = v;
    else if (!strcmp(argv[i], "--priority"))
      priority = v;
    else if (!strcmp(argv[i], "--cpu"))
      cpu = v;
    else if (!strcmp(argv[i], "--work-ns"))
      work_ns = v;
    else if (!strcmp(argv[i], "--delay-ns"))
      delay_ns = v;
    else if (!strcmp(argv[i], "--grid-phase-us"))
      grid_phase_us = v;
    else if (!strcmp(argv[i], "--frame-us"))
      frame_us = v;
    else {
      fprintf(stderr, "cycle-floor: unknown option %s\n", argv[i]);
      return 2;
    }
  }
  if (period_us <= 0 || seconds <= 0 || work_ns <= 0) {
    fprintf(stderr, "cycle-floor: --period-us, --seconds and --work-ns must be positive\n");
    return 2;
  }
  if (grid_phase_us >= period_us || frame_us < period_us || frame_us % period_us != 0 ||
      frame_us / period_us > kMaxSlots) {
    fprintf(stderr,
            "cycle-floor: --grid-phase-us must be below the period, --frame-us a multiple of it "
            "of at most %d periods\n",
            kMaxSlots);
    return 2;
  }
  if (cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET((size_t)cpu, &set);
    if (sched_setaffinity(0, sizeof set, &set) != 0) perror("cycle-floor: sched_setaffinity");
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) perror("cycle-floor: mlockall");
  if (priority > 0) {
    struct sched_param sp = {.sched_priority = (int)priority};
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) perror("cycle-floor: SCHED_FIFO");
  }
  // Calibrate: double the iterations until the median passes the target, then interpolate.
  long iterations = 16;
  while (median_ns(iterations) < work_ns && iterations < (1L << 30)) iterations *= 2;
  iterations = (long)((double)iterations * (double)work_ns / (double)median_ns(iterations));
  if (iterations < 1) iterations = 1;
  const int64_t period = period_us * 1000;
  const int64_t frame = frame_us * 1000;
  const int64_t stretch_ns = median_ns(iterations) + 5000;
  uint64_t stretched = 0;
  int64_t deadline = now_ns() + period;
  if (grid_phase_us >= 0) deadline = (deadline / period + 1) * period + grid_phase_us * 1000;
  const int64_t end = deadline + seconds * 1000000000LL;
  uint64_t cycles = 0;
  while (deadline < end) {
    struct timespec t = {.tv_sec = deadline / 1000000000, .tv_nsec = deadline % 1000000000};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL) == EINTR) {
    }
    const int64_t woke = now_ns();
    // --delay-ns: the work starts that long after the wake-up (spinning meanwhile), to tell a
    // cost of the wake-up itself from one that strikes anywhere in the running time.
    int64_t wake = woke;
    while (wake - woke < delay_ns) wake = now_ns();
    work(iterations);
    const int64_t done = now_ns();
    record(wake_bins, woke - deadline);
    record(work_bins, done - wake);
    ++cycles;
    if (done - wake > stretch_ns) {
      ++stretched;
      ++stretch_slots[(deadline % frame) / period];
    }
    // As cyclictest and the loop: the next deadline after now, late wake-ups skip periods.
    deadline += period;
    while (deadline <= done) deadline += period;
  }
  printf(
      "{\"cycles\": %llu, \"iterations\": %ld, \"work_ns\": %ld, "
      "\"work_us\": {\"p50\": %.2f, \"p99\": %.2f, \"p99.9\": %.2f, \"max\": %.2f}, "
      "\"wake_us\": {\"p50\": %.2f, \"p99\": %.2f, \"p99.9\": %.2f, \"max\": %.2f}, "
      "\"stretch_threshold_us\": %.2f, \"stretched\": %llu, \"frame_us\": %ld, "
      "\"stretch_slots\": [",
      (unsigned long long)cycles, iterations, work_ns, percentile(work_bins, cycles, 0.5),
      percentile(work_bins, cycles, 0.99), percentile(work_bins, cycles, 0.999), max_of(work_bins),
      percentile(wake_bins, cycles, 0.5), percentile(wake_bins, cycles, 0.99),
      percentile(wake_bins, cycles, 0.999), max_of(wake_bins), (double)stretch_ns * 1e-3,
      (unsigned long long)stretched, frame_us);
  for (long i = 0; i < frame_us / period_us; ++i) {
    printf("%s%llu", i ? ", " : "", (unsigned long long)stretch_slots[i]);
  }
  printf("]}\n");
  return 0;
}
