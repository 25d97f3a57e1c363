#include "stagectl/control/clock_pll.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace stagectl {

std::string_view pll_state_name(PllState state) noexcept {
  switch (state) {
    case PllState::kAcquiring:
      return "acquiring";
    case PllState::kLocked:
      return "locked";
    case PllState::kLost:
      return "lost";
    case PllState::kRelocking:
      return "relocking";
  }
  return "unknown";
}

ClockPllParams clock_pll_params(std::int64_t period_ns, std::int64_t rx_phase_ns) noexcept {
  ClockPllParams p;
  p.period_ns = period_ns;
  p.rx_phase_ns = rx_phase_ns;
  // Lock at |e| < T/10 (10 µs at 10 kHz: above 3σ of a few µs of receive jitter, and well
  // inside the T/2 at which a frame would be taken by the wrong period); lost at |e| > T/4.
  p.lock_threshold_ns = std::max<std::int64_t>(1, period_ns / 10);
  p.loss_threshold_ns = std::max<std::int64_t>(1, period_ns / 4);
  return p;
}

ClockPllGains clock_pll_gains(double bandwidth_hz, double damping, double period_s) {
  if (!(bandwidth_hz > 0.0) || !(damping > 0.0) || !(period_s > 0.0)) {
    throw std::invalid_argument("clock PLL: bandwidth, damping and period must be > 0");
  }
  // Error dynamics of the law (docs/clock_sync.md): with p = P − T_drive,
  //   e' = (1 − Kp)·e + p,   p' = p − Ki·e   →   z² − (2 − Kp)·z + (1 − Kp + Ki) = 0.
  // Matched to the poles z = exp(s·T) of s² + 2ζω_n·s + ω_n².
  const double wn_t = 2.0 * std::numbers::pi * bandwidth_hz * period_s;
  double sum = 0.0;      // z1 + z2
  double product = 0.0;  // z1 · z2
  if (damping < 1.0) {
    const double r = std::exp(-damping * wn_t);
    sum = 2.0 * r * std::cos(wn_t * std::sqrt(1.0 - damping * damping));
    product = r * r;
  } else {
    const double root = std::sqrt(damping * damping - 1.0);
    const double z1 = std::exp(-wn_t * (damping - root));
    const double z2 = std::exp(-wn_t * (damping + root));
    sum = z1 + z2;
    product = z1 * z2;
  }
  ClockPllGains g;
  g.kp = 2.0 - sum;
  g.ki = product - 1.0 + g.kp;
  // The pole matching describes the loop only well below the Nyquist frequency (ω_n·T ≤ 1,
  // f_n ≤ rate / 2π); Jury for z² − sum·z + product and positive gains on top.
  const bool stable = product < 1.0 && 1.0 - sum + product > 0.0 && 1.0 + sum + product > 0.0;
  if (wn_t > 1.0 || !stable || !(g.kp > 0.0) || !(g.ki > 0.0)) {
    throw std::invalid_argument("clock PLL: bandwidth " + std::to_string(bandwidth_hz) +
                                " Hz is too high for the period " + std::to_string(period_s) +
                                " s");
  }
  return g;
}

std::int64_t rt_wrap_phase(std::int64_t error_ns, std::int64_t period_ns) noexcept {
  if (period_ns <= 0) return error_ns;
  std::int64_t e = error_ns % period_ns;  // (−T, T)
  if (e > period_ns / 2) e -= period_ns;
  if (e <= -(period_ns - period_ns / 2)) e += period_ns;  // −T/2 itself maps to +T/2 (odd T: ⌈⌉)
  return e;
}

ClockPll::ClockPll(const ClockPllParams& params)
    : params_(params),
      gains_(clock_pll_gains(params.bandwidth_hz, params.damping,
                             static_cast<double>(params.period_ns) * 1e-9)),
      min_period_ns_(static_cast<double>(params.period_ns) * (1.0 - params.max_ppm * 1e-6)),
      max_period_ns_(static_cast<double>(params.period_ns) * (1.0 + params.max_ppm * 1e-6)),
      period_ns_(static_cast<double>(params.period_ns)),
      mean_period_ns_(period_ns_),
      mean_alpha_(std::min(1.0, static_cast<double>(params.period_ns) * 1e-9)) {
  if (params.period_ns <= 0) throw std::invalid_argument("clock PLL: period must be > 0");
  if (params.rx_phase_ns < 0 || params.rx_phase_ns >= params.period_ns) {
    throw std::invalid_argument("clock PLL: rx_phase must be in [0, period)");
  }
  if (!(params.max_ppm > 0.0) || params.max_ppm >= 1e5) {
    throw std::invalid_argument("clock PLL: max_ppm must be in (0, 1e5)");
  }
  if (params.lock_cycles < 1 || params.loss_cycles < 1 || params.lock_threshold_ns <= 0 ||
      params.loss_threshold_ns < params.lock_threshold_ns) {
    throw std::invalid_argument(
        "clock PLL: lock/loss cycles must be ≥ 1, 0 < lock threshold ≤ loss threshold");
  }
}

void ClockPll::rt_reset() noexcept {
  state_ = PllState::kAcquiring;
  phase_set_ = false;
  period_ns_ = static_cast<double>(params_.period_ns);
  mean_period_ns_ = period_ns_;
  fraction_ns_ = 0.0;
  last_error_ns_ = 0;
  good_cycles_ = 0;
  bad_cycles_ = 0;
  since_phase_set_ = 0;
}

double ClockPll::period_ppm() const noexcept {
  return (period_ns_ / static_cast<double>(params_.period_ns) - 1.0) * 1e6;
}

double ClockPll::mean_period_ppm() const noexcept {
  return (mean_period_ns_ / static_cast<double>(params_.period_ns) - 1.0) * 1e6;
}

int ClockPll::rt_after_outlier(int good_cycles) const noexcept {
  return std::max(0, good_cycles - std::max(1, params_.lock_cycles / 10));
}

std::int64_t ClockPll::rt_advance(std::int64_t deadline_ns, double correction_ns) noexcept {
  const double step = period_ns_ - correction_ns + fraction_ns_;
  const auto whole = static_cast<std::int64_t>(std::llround(step));
  fraction_ns_ = step - static_cast<double>(whole);
  return deadline_ns + whole;
}

std::int64_t ClockPll::rt_update(std::int64_t deadline_ns, bool has_frame,
                                 std::int64_t rx_ns) noexcept {
  if (!has_frame) {
    // Holdover: the phase stays, the period estimate carries on.
    if (phase_set_ && state_ != PllState::kLost) {
      ++since_phase_set_;
      // A cycle without a frame costs what an outlier costs: on a loaded host a frame misses
      // its window every few dozen cycles, and a reset here kept the PLL from ever reporting
      // a lock it had (beside User-Mode Linux: phase error 2 µs, never 100 frames in a row).
      good_cycles_ = rt_after_outlier(good_cycles_);
      if (++bad_cycles_ >= params_.loss_cycles) {
        if (state_ == PllState::kLocked) ++losses_;
        // Acquiring with no frames: start over at the next frame, like a lost lock.
        if (state_ == PllState::kAcquiring) {
          phase_set_ = false;
        } else {
          state_ = PllState::kLost;
        }
        bad_cycles_ = 0;
      }
    }
    return rt_advance(deadline_ns, 0.0);
  }
  const std::int64_t error =
      rt_wrap_phase(deadline_ns - rx_ns - params_.rx_phase_ns, params_.period_ns);
  last_error_ns_ = error;
  const std::int64_t magnitude = error < 0 ? -error : error;
  if (state_ == PllState::kLost && phase_set_ && magnitude <= params_.loss_threshold_ns) {
    // Holdover kept the phase: relock on the law (the first frame after a host stall is
    // often a late one of a burst, and setting the phase to it would be a wrong step).
    state_ = PllState::kRelocking;
    good_cycles_ = 0;
    bad_cycles_ = 0;
  }
  if (!phase_set_ || state_ == PllState::kLost) {
    // Acquisition (or relocking): the phase is set directly, the period estimate kept.
    if (state_ == PllState::kLost) state_ = PllState::kRelocking;
    phase_set_ = true;
    ++phase_steps_;
    since_phase_set_ = 0;
    good_cycles_ = 0;
    bad_cycles_ = 0;
    fraction_ns_ = 0.0;
    return rt_advance(deadline_ns, static_cast<double>(error));
  }
  ++since_phase_set_;
  // The law sees e clipped to ±lock_threshold: receive delays (a descheduled sender, a late
  // wake-up) are one-sided and heavy-tailed, and one 100 µs outlier must not move the deadlines
  // more than a normal sample. Gaussian jitter of σ ≪ the threshold is not affected (at 3.3σ
  // the bias is ~1e-4 σ); a skewed distribution is tracked near its bulk instead of its mean.
  const auto threshold = static_cast<double>(params_.lock_threshold_ns);
  const double e = std::clamp(static_cast<double>(error), -threshold, threshold);
  period_ns_ = std::clamp(period_ns_ - gains_.ki * e, min_period_ns_, max_period_ns_);
  mean_period_ns_ += mean_alpha_ * (period_ns_ - mean_period_ns_);
  // Leaky: an outlier costs a tenth of lock_cycles instead of all of them, so that a few per
  // cent of late frames (a loaded host) do not keep the loop from ever reporting the lock it
  // has; more than one in eleven and it never locks.
  good_cycles_ =
      magnitude < params_.lock_threshold_ns ? good_cycles_ + 1 : rt_after_outlier(good_cycles_);
  bad_cycles_ = magnitude > params_.loss_threshold_ns ? bad_cycles_ + 1 : 0;
  if (state_ == PllState::kLocked) {
    if (bad_cycles_ >= params_.loss_cycles) {
      state_ = PllState::kLost;
      ++losses_;
      bad_cycles_ = 0;
    }
  } else if (good_cycles_ >= params_.lock_cycles) {
    state_ = PllState::kLocked;
    ++locks_;
    last_lock_cycles_ = since_phase_set_;
    bad_cycles_ = 0;
  } else if (bad_cycles_ >= params_.loss_cycles) {
    // Never locked on this phase: take the next frame's phase directly.
    if (state_ == PllState::kRelocking) state_ = PllState::kLost;
    phase_set_ = false;
    bad_cycles_ = 0;
  }
  return rt_advance(deadline_ns, gains_.kp * e);
}

}  // namespace stagectl
