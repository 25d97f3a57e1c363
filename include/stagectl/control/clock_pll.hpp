#pragma once
// The timer-clock loop's phase-locked loop on the drive's encoder frames (docs/clock_sync.md).
//
// A real drive's clock runs tens of ppm off the host's: a loop on the host's own grid slips one
// period against the drive every 1 / (ppm · 1e-6 · rate_hz) seconds (a cycle without a frame,
// then one with two). This second-order DPLL (the idea of LinuxCNC's hm2 DPLL and of EtherCAT's
// distributed clocks, here on the receive timestamps of the frames themselves) makes the loop's
// deadlines follow the drive: each deadline is placed rx_phase after the frame's arrival.
//
// Per loop cycle, rt_update gets the deadline the cycle served and, when the cycle used a
// frame, that frame's receive time a. The phase error is
//     e = wrap(deadline − a − rx_phase)   into (−T/2, T/2]
// (positive: the deadline is late), and the PI law gives the next deadline and period
//     deadline' = deadline + P − Kp · e_c,   P' = clamp(P − Ki · e_c, T·(1 ± max_ppm·1e-6)),
// with e_c = e clipped to ±lock_threshold (receive delays are one-sided and heavy-tailed: an
// outlier moves the deadlines no more than a normal sample).
// The gains come from the natural frequency f_n = ω_n / 2π and the damping ζ by matching the
// error dynamics' poles to z = exp(s·T) of s² + 2ζω_n s + ω_n² (clock_pll_gains).
// A cycle without a frame leaves the phase alone and carries on with P (holdover).
//
// States: acquiring (no phase yet; the first frame sets it directly, the stage is disabled
// then) → locked (|e| < lock_threshold for lock_cycles cycles, an outlier or a cycle without a
// frame taking back a tenth of them) → lost (no frame, or
// |e| > loss_threshold, for loss_cycles cycles in a row; holdover on the last period) →
// relocking (the next frame within loss_threshold of the held-over phase continues the law;
// one further off sets the phase directly again, the period estimate kept) → locked.
//
// Pure: no I/O, clock, thread or allocation. Times are integer nanoseconds of the host's
// CLOCK_MONOTONIC (the caller's); the period estimate keeps its fraction of a nanosecond.
// Thread contract: owned by the loop thread; rt_* are noexcept and allocate nothing.

#include <cstdint>
#include <string_view>

namespace stagectl {

enum class PllState : std::uint8_t { kAcquiring = 0, kLocked, kLost, kRelocking };
std::string_view pll_state_name(PllState state) noexcept;  // "acquiring", "locked", ...

struct ClockPllParams {
  std::int64_t period_ns = 100'000;   // nominal period T (loop.rate_hz)
  std::int64_t rx_phase_ns = 20'000;  // the deadline this long after the frame (loop.rx_phase_us)
  // Natural frequency f_n = ω_n / 2π [Hz] and damping ζ of the loop (docs/clock_sync.md).
  double bandwidth_hz = 10.0;
  double damping = 0.7071;
  // The period estimate stays within T·(1 ± max_ppm·1e-6): a crystal is good to ±100 ppm, so
  // anything beyond is a wrong measurement, not a clock.
  double max_ppm = 500.0;
  std::int64_t lock_threshold_ns = 10'000;  // |e| below this ...
  int lock_cycles = 100;                    // ... for this many cycles in a row: locked
  std::int64_t loss_threshold_ns = 25'000;  // |e| above this, or no frame, ...
  int loss_cycles = 100;                    // ... for this many cycles in a row: lost
};

// The defaults for a loop period: thresholds in fractions of the period (lock T/10, loss T/4),
// the rest as in ClockPllParams.
ClockPllParams clock_pll_params(std::int64_t period_ns, std::int64_t rx_phase_ns) noexcept;

struct ClockPllGains {
  double kp = 0.0;  // phase: fraction of e taken off the next deadline
  double ki = 0.0;  // period: fraction of e taken off the period estimate
};
// Kp = 2 − 2·r·cos(ω_d·T), Ki = r² − 1 + Kp with r = exp(−ζ·ω_n·T), ω_d = ω_n·√(1 − ζ²)
// (ζ < 1; ζ ≥ 1 uses the real-pole form). Throws std::invalid_argument for f_n ≤ 0, ζ ≤ 0 or
// an unstable pair (ω_n·T too large).
ClockPllGains clock_pll_gains(double bandwidth_hz, double damping, double period_s);

// e wrapped into (−T/2, T/2].
std::int64_t rt_wrap_phase(std::int64_t error_ns, std::int64_t period_ns) noexcept;

class ClockPll {
 public:
  // Throws std::invalid_argument on bad parameters (set-up, not the loop thread).
  explicit ClockPll(const ClockPllParams& params);

  // Back to acquiring with the nominal period; the counters are kept.
  void rt_reset() noexcept;
  // One loop cycle: `deadline_ns` is the deadline the cycle served; `has_frame` whether it used
  // a frame, received at `rx_ns`. Returns the next deadline (later than deadline_ns by about a
  // period; by half to one and a half periods when the phase is set directly).
  std::int64_t rt_update(std::int64_t deadline_ns, bool has_frame, std::int64_t rx_ns) noexcept;

  PllState state() const noexcept { return state_; }
  bool locked() const noexcept { return state_ == PllState::kLocked; }
  // The deadlines follow a frame's phase (acquiring after its first frame, locked, relocking).
  bool phase_set() const noexcept { return phase_set_ && state_ != PllState::kLost; }
  std::uint64_t locks() const noexcept { return locks_; }    // → locked transitions
  std::uint64_t losses() const noexcept { return losses_; }  // locked → lost transitions
  // Times the phase was set directly (acquisition, relocking off the held-over phase): the
  // deadlines step by up to half a period, so which frame belongs to which period starts anew.
  std::uint64_t phase_steps() const noexcept { return phase_steps_; }
  std::int64_t phase_error_ns() const noexcept { return last_error_ns_; }  // the last e
  double period_estimate_ns() const noexcept { return period_ns_; }
  // (P / T − 1) · 1e6: a drive whose clock runs +100 ppm fast gives ≈ −100.
  double period_ppm() const noexcept;
  // The period estimate averaged over about a second (a first-order low-pass, τ = 1 s): the
  // estimate itself moves with the receive jitter (≈ 13 ppm RMS at σ = 3 µs, 10 Hz), the
  // average is the drive's clock to a ppm. In ppm like period_ppm.
  double mean_period_ppm() const noexcept;
  // Cycles from the phase being set (first frame, or relocking) to the last lock.
  std::int64_t last_lock_cycles() const noexcept { return last_lock_cycles_; }
  const ClockPllParams& params() const noexcept { return params_; }
  const ClockPllGains& gains() const noexcept { return gains_; }

 private:
  std::int64_t rt_advance(std::int64_t deadline_ns, double correction_ns) noexcept;
  // The lock count after an outlier or a cycle without a frame: a tenth of lock_cycles off.
  int rt_after_outlier(int good_cycles) const noexcept;

  ClockPllParams params_;
  ClockPllGains gains_;
  double min_period_ns_;
  double max_period_ns_;
  PllState state_ = PllState::kAcquiring;
  bool phase_set_ = false;
  double period_ns_;
  double fraction_ns_ = 0.0;  // the part of a nanosecond the deadlines have not taken yet
  double mean_period_ns_;
  double mean_alpha_;  // T / 1 s
  std::int64_t last_error_ns_ = 0;
  int good_cycles_ = 0;  // |e| < lock threshold (leaky: an outlier takes lock_cycles / 10)
  int bad_cycles_ = 0;   // no frame or |e| > loss threshold, in a row
  std::int64_t since_phase_set_ = 0;
  std::int64_t last_lock_cycles_ = -1;
  std::uint64_t locks_ = 0;
  std::uint64_t losses_ = 0;
  std::uint64_t phase_steps_ = 0;
};

}  // namespace stagectl
