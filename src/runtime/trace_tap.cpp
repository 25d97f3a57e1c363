#include "stagectl/runtime/trace_tap.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace stagectl {

TraceTapSettings trace_tap_settings(const ControllerConfig& config) {
  TraceTapSettings s;
  s.sample_time = config.loop.sample_time();
  s.pre_samples = std::llround(config.trace.pre_trigger_s * config.loop.rate_hz);
  s.post_samples =
      std::max<std::int64_t>(1, std::llround(config.trace.post_trigger_s * config.loop.rate_hz));
  return s;
}

TraceTap::TraceTap(const TraceTapSettings& settings)
    : settings_(settings), ring_(settings.ring_capacity), history_size_(0) {
  if (settings.pre_samples < 0 || settings.post_samples < 1 ||
      settings.pre_samples + settings.post_samples > (std::int64_t{1} << 26)) {
    throw std::invalid_argument(
        "TraceTap: the capture needs pre ≥ 0 and post ≥ 1 samples, "
        "together at most 2^26; got pre " +
        std::to_string(settings.pre_samples) + ", post " + std::to_string(settings.post_samples));
  }
  history_size_ = static_cast<std::size_t>(settings.pre_samples + settings.post_samples);
  history_ = std::make_unique<TraceSample[]>(history_size_);
}

std::uint32_t TraceTap::start_stream(int decimate) noexcept {
  const std::uint32_t epoch = ++next_epoch_;
  const auto d = static_cast<std::uint64_t>(decimate < 1 ? 1 : decimate);
  stream_.store((d << 32) | epoch, std::memory_order_release);
  return epoch;
}

void TraceTap::stop_stream() noexcept {
  stream_.store(0, std::memory_order_release);
}

void TraceTap::rt_record(const TraceSample& sample, bool fault_tripped) noexcept {
  const std::uint64_t stream = stream_.load(std::memory_order_acquire);
  const auto decimate = static_cast<std::int64_t>(stream >> 32);
  // k multiple of the decimation, as `stagectl sim --trace-decimation` keeps its rows.
  if (decimate > 0 && sample.k % decimate == 0) {
    TraceSample s = sample;
    s.epoch = static_cast<std::uint32_t>(stream & 0xffffffffu);
    ring_.rt_push(s);  // a full ring counts the sample (overflows) and drops it
  }

  const std::uint8_t state = state_.load(std::memory_order_acquire);
  const bool requested = trigger_requested_.load(std::memory_order_relaxed) &&
                         trigger_requested_.exchange(false, std::memory_order_acq_rel);
  if (state == kReady) {
    // The writer has the history: nothing is written until it re-arms.
    if (fault_tripped || requested) missed_triggers_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  history_[static_cast<std::size_t>(written_ % history_size_)] = sample;
  ++written_;
  if (state == kArmed) {
    if (!fault_tripped && !requested) return;
    info_.trigger = fault_tripped ? TraceTrigger::kFault : TraceTrigger::kCommand;
    info_.cause = fault_tripped ? sample.fault : SafetyCause::kNone;
    info_.trigger_k = sample.k;
    info_.trigger_t = sample.t;
    trigger_index_ = written_ - 1;
    post_left_ = settings_.post_samples - 1;  // the trigger cycle is the first after it
  } else {
    if (fault_tripped || requested) missed_triggers_.fetch_add(1, std::memory_order_relaxed);
    --post_left_;
  }
  if (post_left_ <= 0) {
    captures_.fetch_add(1, std::memory_order_relaxed);
    state_.store(kReady, std::memory_order_release);
  } else if (state == kArmed) {
    state_.store(kPost, std::memory_order_relaxed);  // only the loop reads kPost
  }
}

void TraceTap::rt_record(std::int64_t k, const LoopInput& input, const LoopOutput& out,
                         const Theta& theta, SafetyCause latched_cause) noexcept {
  if (k == last_k_ && !out.safety.tripped) return;
  last_k_ = k;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  TraceSample s;
  s.k = k;
  s.t = static_cast<double>(k) * settings_.sample_time;
  s.r = out.closed ? out.cycle.reference.position : kNaN;
  s.y = out.closed ? out.cycle.measured : (input.fresh ? input.measured_position : kNaN);
  s.e = out.closed ? out.cycle.error : kNaN;
  s.u = out.send ? out.force : 0.0;
  s.u_ff = out.closed ? out.cycle.u_ff : kNaN;
  s.theta = theta;
  s.state = out.state;
  s.fault = out.safety.latched ? latched_cause : SafetyCause::kNone;
  rt_record(s, out.safety.tripped);
}

TraceCaptureInfo TraceTap::read_capture(std::vector<TraceSample>& out) const {
  out.clear();
  const std::uint8_t state = state_.load(std::memory_order_acquire);
  if (state == kArmed) return {};
  TraceCaptureInfo info = info_;
  const std::uint64_t pre =
      std::min<std::uint64_t>(trigger_index_, static_cast<std::uint64_t>(settings_.pre_samples));
  const std::uint64_t first = trigger_index_ - pre;
  out.reserve(static_cast<std::size_t>(written_ - first));
  for (std::uint64_t i = first; i < written_; ++i) {
    out.push_back(history_[static_cast<std::size_t>(i % history_size_)]);
  }
  info.pre = static_cast<std::size_t>(pre);
  info.post = static_cast<std::size_t>(written_ - trigger_index_);
  info.complete = state == kReady;
  return info;
}

void TraceTap::rearm() noexcept {
  if (state_.load(std::memory_order_acquire) != kReady) return;
  written_ = 0;
  trigger_index_ = 0;
  post_left_ = 0;
  info_ = TraceCaptureInfo{};
  state_.store(kArmed, std::memory_order_release);
}

}  // namespace stagectl
