// The clock PLL (control/clock_pll.hpp) against a simulated drive: frames sent on the drive's
// own clock (±200 ppm off the host's), received with Gaussian jitter, ~1 % lost on the bus.
// A simulated loop takes, at each of its deadlines, the frames that arrived by then (or, if
// none, the first one within a receive window), as RtLoop::rt_cycle_timer_clock does. Checks:
// the lock time (from the loop's bandwidth), the steady-state phase error (from the jitter),
// that once locked every period uses exactly one new sample, holdover / loss / re-lock, and
// that the host's free grid slips at the rate the clock offset predicts.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <deque>
#include <numbers>
#include <random>

#include "stagectl/control/clock_pll.hpp"

namespace stagectl {
namespace {

constexpr std::int64_t kPeriod = 100'000;  // 10 kHz
constexpr std::int64_t kRxPhase = 20'000;  // loop.rx_phase_us default
constexpr std::int64_t kWindow = 30'000;   // loop.rx_window_us default
constexpr double kJitterNs = 3'000.0;      // σ of the receive time
constexpr double kLossProbability = 0.01;

// Drive frames: sample n sent at n · T / (1 + ppm·1e-6) (+ an initial offset), received with
// jitter, or lost.
class Drive {
 public:
  Drive(double ppm, std::uint64_t seed, double loss = kLossProbability)
      : period_(static_cast<double>(kPeriod) / (1.0 + ppm * 1e-6)), loss_(loss), rng_(seed) {}
  struct Frame {
    std::int64_t sequence;
    std::int64_t rx_ns;
  };
  // Frames with nominal send time up to `until_ns` join the bus (in arrival order).
  void produce(std::int64_t until_ns) {
    while (send_time(next_) <= static_cast<double>(until_ns)) {
      const double rx = send_time(next_) + jitter_(rng_);
      const bool missing = missing_every_ > 0 && next_ % missing_every_ == missing_every_ - 1;
      const bool lost = silent_ || missing || uniform_(rng_) < loss_;
      if (!lost) {
        const Frame f{next_, static_cast<std::int64_t>(std::llround(rx))};
        // Jitter may reorder neighbours in time; a socket queue keeps send order, and a frame
        // is received no earlier than its predecessor.
        const std::int64_t t = queue_.empty() ? f.rx_ns : std::max(f.rx_ns, queue_.back().rx_ns);
        queue_.push_back({f.sequence, t});
      }
      ++next_;
    }
  }
  std::deque<Frame>& queue() { return queue_; }
  void set_silent(bool s) { silent_ = s; }
  // Every n-th frame missing (a loaded host: the frame is past its cycle's window); 0: none.
  void set_missing_every(std::int64_t n) { missing_every_ = n; }

 private:
  double send_time(std::int64_t n) const { return 7'300.0 + static_cast<double>(n) * period_; }
  double period_;
  double loss_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> jitter_{0.0, kJitterNs};
  std::uniform_real_distribution<double> uniform_{0.0, 1.0};
  std::int64_t next_ = 0;
  bool silent_ = false;
  std::int64_t missing_every_ = 0;
  std::deque<Frame> queue_;
};

struct CycleResult {
  bool fresh = false;
  std::int64_t sequence = -1;  // newest used
  std::int64_t rx_ns = 0;
};

// The loop's receive at a deadline: everything queued by then (the newest is used), else the
// first frame within the window.
CycleResult take(Drive& drive, std::int64_t deadline) {
  drive.produce(deadline + kWindow + 200'000);  // jitter reaches far beyond 3σ
  CycleResult r;
  auto& q = drive.queue();
  while (!q.empty() && q.front().rx_ns <= deadline) {
    r = {true, q.front().sequence, q.front().rx_ns};
    q.pop_front();
  }
  if (!r.fresh && !q.empty() && q.front().rx_ns <= deadline + kWindow) {
    r = {true, q.front().sequence, q.front().rx_ns};
    q.pop_front();
  }
  return r;
}

// The loop's sample_slips: over fresh cycles, |sequence gap − periods elapsed|.
struct SlipCounter {
  std::int64_t last_sequence = -1;
  std::int64_t last_cycle = 0;
  std::int64_t slips = 0;
  void fresh(std::int64_t cycle, std::int64_t sequence) {
    if (last_sequence >= 0) {
      slips += std::llabs((sequence - last_sequence) - (cycle - last_cycle));
    }
    last_sequence = sequence;
    last_cycle = cycle;
  }
};

struct Run {
  std::int64_t first_lock_cycle = -1;  // loop cycles from the first frame to locked
  std::int64_t slips_after_lock = 0;
  std::int64_t slips_before_lock = 0;
  double mean_error = 0.0;  // steady state (after 5 settling times)
  double rms_error = 0.0;
  double mean_ppm = 0.0;          // period estimate, steady state
  double last_mean_ppm = 0.0;     // ClockPll::mean_period_ppm at the end (the 1 s average)
  std::int64_t double_takes = 0;  // fresh cycles whose sample gap was > 1 (lost aside)
  std::int64_t fresh_cycles = 0;  // cycles that used a frame
  bool locked_at_end = false;
  std::uint64_t locks = 0;
  std::uint64_t losses = 0;
};

// The drive's frames that never arrive: lost at random, and every n-th one (0: none).
struct Missing {
  double loss = kLossProbability;
  std::int64_t every = 0;
};

// Cycles to settle to 2 %: 4 / (ζ·ω_n·T).
std::int64_t settling_cycles(const ClockPllParams& p) {
  const double zeta_wn_t =
      p.damping * 2.0 * std::numbers::pi * p.bandwidth_hz * static_cast<double>(p.period_ns) * 1e-9;
  return static_cast<std::int64_t>(std::ceil(4.0 / zeta_wn_t));
}

Run run_locked(double ppm, std::uint64_t seed, std::int64_t cycles, Missing missing = {}) {
  const ClockPllParams params = clock_pll_params(kPeriod, kRxPhase);
  ClockPll pll(params);
  Drive drive(ppm, seed, missing.loss);
  drive.set_missing_every(missing.every);
  Run run;
  SlipCounter slips;
  std::int64_t deadline = 43'000;  // the loop starts at a phase of its own
  std::int64_t first_frame_cycle = -1;
  const std::int64_t steady_from = 5 * settling_cycles(params);
  double sum = 0.0, sum2 = 0.0, sum_ppm = 0.0;
  std::int64_t n = 0, prev_slips = 0;
  for (std::int64_t k = 0; k < cycles; ++k) {
    const CycleResult r = take(drive, deadline);
    if (r.fresh && first_frame_cycle < 0) first_frame_cycle = k;
    if (r.fresh) slips.fresh(k, r.sequence);
    run.fresh_cycles += r.fresh ? 1 : 0;
    const std::int64_t next = pll.rt_update(deadline, r.fresh, r.rx_ns);
    if (pll.locked() && run.first_lock_cycle < 0) run.first_lock_cycle = k - first_frame_cycle;
    if (run.first_lock_cycle >= 0) {
      run.slips_after_lock += slips.slips - prev_slips;
    } else {
      run.slips_before_lock += slips.slips - prev_slips;
    }
    prev_slips = slips.slips;
    if (first_frame_cycle >= 0 && k - first_frame_cycle >= steady_from && r.fresh) {
      const double e = static_cast<double>(pll.phase_error_ns());
      sum += e;
      sum2 += e * e;
      sum_ppm += pll.period_ppm();
      ++n;
    }
    deadline = next;
  }
  run.mean_error = sum / static_cast<double>(n);
  run.rms_error = std::sqrt(sum2 / static_cast<double>(n));
  run.mean_ppm = sum_ppm / static_cast<double>(n);
  run.last_mean_ppm = pll.mean_period_ppm();
  run.locked_at_end = pll.locked();
  run.locks = pll.locks();
  run.losses = pll.losses();
  return run;
}

TEST(ClockPll, GainsMatchTheContinuousLoopForSmallBandwidth) {
  // ω_n·T ≪ 1: Kp → 2ζω_n·T, Ki → (ω_n·T)².
  const double wn_t = 2.0 * std::numbers::pi * 10.0 * 1e-4;
  const ClockPllGains g = clock_pll_gains(10.0, 0.7071, 1e-4);
  EXPECT_NEAR(g.kp, 2.0 * 0.7071 * wn_t, 0.01 * g.kp);
  EXPECT_NEAR(g.ki, wn_t * wn_t, 0.01 * g.ki);
  // Overdamped form agrees with the underdamped one at ζ → 1.
  const ClockPllGains a = clock_pll_gains(10.0, 0.99999, 1e-4);
  const ClockPllGains b = clock_pll_gains(10.0, 1.00001, 1e-4);
  EXPECT_NEAR(a.kp, b.kp, 1e-4 * a.kp);  // Kp ∝ ζ: 2e-5 apart
  EXPECT_NEAR(a.ki, b.ki, 1e-4 * a.ki);
  EXPECT_THROW(clock_pll_gains(5000.0, 0.7, 1e-4), std::invalid_argument);  // ω_n·T = π
  EXPECT_THROW(clock_pll_gains(0.0, 0.7, 1e-4), std::invalid_argument);
}

TEST(ClockPll, WrapsThePhaseIntoHalfPeriods) {
  EXPECT_EQ(rt_wrap_phase(0, kPeriod), 0);
  EXPECT_EQ(rt_wrap_phase(kPeriod / 2, kPeriod), kPeriod / 2);
  EXPECT_EQ(rt_wrap_phase(-kPeriod / 2, kPeriod), kPeriod / 2);
  EXPECT_EQ(rt_wrap_phase(kPeriod / 2 + 1, kPeriod), -kPeriod / 2 + 1);
  EXPECT_EQ(rt_wrap_phase(3 * kPeriod + 5, kPeriod), 5);
  EXPECT_EQ(rt_wrap_phase(-7 * kPeriod - 5, kPeriod), -5);
}

void expect_locked_run(double ppm, std::uint64_t seed) {
  const ClockPllParams params = clock_pll_params(kPeriod, kRxPhase);
  constexpr std::int64_t kCycles = 60'000;  // 6 s of drive time
  const Run run = run_locked(ppm, seed, kCycles);
  // Lock: the first frame sets the phase; the frequency step of ppm then gives a transient of
  // at most ppm·1e-6 / ω_n (3 µs at 200 ppm, 10 Hz) below the lock threshold, so lock comes
  // after lock_cycles plus at most one settling time 4 / (ζ·ω_n·T).
  const std::int64_t bound = params.lock_cycles + settling_cycles(params);
  ASSERT_GE(run.first_lock_cycle, params.lock_cycles);
  EXPECT_LE(run.first_lock_cycle, bound) << "ppm " << ppm;
  // Steady state: e = deadline − arrival − rx_phase holds the receive jitter itself (σ) plus
  // the deadline's own wander, which the loop's noise bandwidth B_L ≈ ω_n(ζ + 1/4ζ)/2 makes
  // σ·√(2·B_L·T) ≈ 0.08σ: RMS within [0.9σ, 1.1σ]. The type-II loop has no steady-state error
  // for a frequency offset: the mean within 0.1σ (its standard error is ≈ 0.01σ here).
  EXPECT_LT(std::fabs(run.mean_error), 0.1 * kJitterNs) << "ppm " << ppm;
  EXPECT_GT(run.rms_error, 0.9 * kJitterNs);
  EXPECT_LT(run.rms_error, 1.1 * kJitterNs);
  // The period estimate: the drive's period T/(1 + ppm·1e-6) is ≈ −ppm in period ppm. Its
  // noise is Ki·σ integrated over ~1/(ζω_n T) cycles ≈ 1.3 ns = 13 ppm RMS; its mean over the
  // steady state is much tighter.
  EXPECT_NEAR(run.mean_ppm, -ppm, 3.0) << "ppm " << ppm;
  EXPECT_NEAR(run.last_mean_ppm, -ppm, 3.0) << "ppm " << ppm;  // the 1 s average
  // Never a slip once locked (lost frames are sequence gaps the periods match).
  EXPECT_EQ(run.slips_after_lock, 0) << "ppm " << ppm;
  std::printf(
      "ppm %+.0f: lock after %lld cycles (bound %lld), phase error mean %.1f ns rms %.1f ns, "
      "period %.2f ppm, slips before lock %lld\n",
      ppm, static_cast<long long>(run.first_lock_cycle), static_cast<long long>(bound),
      run.mean_error, run.rms_error, run.mean_ppm, static_cast<long long>(run.slips_before_lock));
  ::testing::Test::RecordProperty("lock_cycles_" + std::to_string(static_cast<int>(ppm)),
                                  std::to_string(run.first_lock_cycle));
}

TEST(ClockPll, LocksToAFastDriveWithoutSlipping) {
  expect_locked_run(+200.0, 11);
}
TEST(ClockPll, LocksToASlowDriveWithoutSlipping) {
  expect_locked_run(-200.0, 12);
}

// Every locked period uses exactly one new sample: with 1 % lost frames the only gaps are the
// lost ones, and no cycle takes two frames.
TEST(ClockPll, EveryLockedPeriodTakesExactlyOneNewSample) {
  ClockPll pll(clock_pll_params(kPeriod, kRxPhase));
  Drive drive(+200.0, 21);
  std::int64_t deadline = 91'000;
  std::int64_t last_sequence = -1;
  std::int64_t last_cycle = -1;
  std::int64_t checked = 0;
  for (std::int64_t k = 0; k < 40'000; ++k) {
    const CycleResult r = take(drive, deadline);
    if (r.fresh && pll.locked() && last_sequence >= 0) {
      // Sequence gap equals the periods elapsed (the missing ones were lost on the bus) ...
      ASSERT_EQ(r.sequence - last_sequence, k - last_cycle) << "cycle " << k;
      ++checked;
    }
    if (r.fresh) {
      last_sequence = r.sequence;
      last_cycle = k;
    }
    deadline = pll.rt_update(deadline, r.fresh, r.rx_ns);
  }
  EXPECT_GT(checked, 35'000);
  // ... and a missed cycle is a lost frame: the drive's sample arrived in its own period or
  // not at all (the queue holds nothing older than the deadline just served).
}

// Frames stop: lost after loss_cycles (holdover on the period estimate); they return: relocked,
// and the holdover kept the phase (the first error after the gap is within the lock threshold).
TEST(ClockPll, LosesLockWhenFramesStopAndRelocksWhenTheyReturn) {
  const ClockPllParams params = clock_pll_params(kPeriod, kRxPhase);
  ClockPll pll(params);
  Drive drive(-200.0, 31, 0.0);
  std::int64_t deadline = 12'000;
  auto cycle = [&] {
    const CycleResult r = take(drive, deadline);
    deadline = pll.rt_update(deadline, r.fresh, r.rx_ns);
    return r;
  };
  for (int k = 0; k < 20'000; ++k) cycle();
  ASSERT_TRUE(pll.locked());
  EXPECT_EQ(pll.locks(), 1u);
  EXPECT_EQ(pll.losses(), 0u);
  drive.set_silent(true);
  // The frames already on the bus come first; silence starts at the first cycle without one.
  int cycles_to_loss = 0;
  while (cycle().fresh) {
  }
  ++cycles_to_loss;
  const double ppm_before = pll.period_ppm();
  while (pll.state() != PllState::kLost && cycles_to_loss < 10 * params.loss_cycles) {
    cycle();
    ++cycles_to_loss;
  }
  EXPECT_EQ(pll.state(), PllState::kLost);
  EXPECT_EQ(cycles_to_loss, params.loss_cycles);
  EXPECT_EQ(pll.losses(), 1u);
  for (int k = 0; k < 1000; ++k) cycle();  // 0.1 s of holdover
  EXPECT_EQ(pll.period_ppm(), ppm_before);
  drive.set_silent(false);
  CycleResult r;
  do {
    r = cycle();
  } while (!r.fresh);
  EXPECT_EQ(pll.state(), PllState::kRelocking);
  // Holdover over 1100 cycles with a period estimate good to a few ppm: a drift of well under
  // the lock threshold (100 ppm · 0.11 s would be 11 µs), plus the jitter.
  EXPECT_LT(std::llabs(pll.phase_error_ns()), params.lock_threshold_ns);
  for (int k = 0; k < 5'000 && !pll.locked(); ++k) cycle();
  EXPECT_TRUE(pll.locked());
  EXPECT_EQ(pll.locks(), 2u);
  EXPECT_EQ(pll.losses(), 1u);
}

// A loaded host: one cycle in 20 without a frame. Each costs a tenth of lock_cycles, like an
// outlier (a reset to zero would never see lock_cycles frames in a row). The count gains
// 19 − 10 = 9 per 20 cycles, so it reaches lock_cycles after ~20·lock_cycles/9 cycles; and
// once locked it stays locked.
TEST(ClockPll, LocksThroughACycleWithoutAFrameInTwenty) {
  const ClockPllParams params = clock_pll_params(kPeriod, kRxPhase);
  const auto run = run_locked(+50.0, 41, 50'000, Missing{0.0, 20});
  // Not vacuous: one cycle in 20 had no frame.
  EXPECT_NEAR(static_cast<double>(run.fresh_cycles), 50'000.0 * 19.0 / 20.0, 50.0);
  ASSERT_GE(run.first_lock_cycle, 0) << "never locked";
  const auto count_cycles = static_cast<std::int64_t>(20.0 * params.lock_cycles / 9.0);
  EXPECT_LE(run.first_lock_cycle, settling_cycles(params) + count_cycles + 20);
  EXPECT_TRUE(run.locked_at_end);
  EXPECT_EQ(run.locks, 1u);
  EXPECT_EQ(run.losses, 0u);
  // 5 s: the 1 s average of the period estimate has settled to the drive's clock.
  EXPECT_NEAR(run.last_mean_ppm, -50.0, 2.0);
}

// Without the PLL, the loop on the host's grid slips against a drive 200 ppm off: one sample
// every 1 / (200e-6) periods, 4 in 20 000 periods.
TEST(ClockPll, TheHostGridSlipsAgainstADriftingDrive) {
  Drive drive(+200.0, 41, 0.0);
  SlipCounter slips;
  constexpr std::int64_t kCycles = 20'000;
  for (std::int64_t k = 0; k < kCycles; ++k) {
    const CycleResult r = take(drive, 50'000 + k * kPeriod);
    if (r.fresh) slips.fresh(k, r.sequence);
  }
  const double expected = static_cast<double>(kCycles) * 200e-6;
  EXPECT_GE(static_cast<double>(slips.slips), expected - 1.0);
  std::printf("free grid at +200 ppm: %lld slips in %lld periods (expected %.0f)\n",
              static_cast<long long>(slips.slips), static_cast<long long>(kCycles), expected);
}

TEST(ClockPll, RefusesBadParameters) {
  ClockPllParams p = clock_pll_params(kPeriod, kRxPhase);
  p.rx_phase_ns = kPeriod;
  EXPECT_THROW(ClockPll{p}, std::invalid_argument);
  p = clock_pll_params(kPeriod, kRxPhase);
  p.loss_threshold_ns = p.lock_threshold_ns - 1;
  EXPECT_THROW(ClockPll{p}, std::invalid_argument);
}

}  // namespace
}  // namespace stagectl
