#include "stagectl/config/derived.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <string>
#include <string_view>
#include <utility>

#include "stagectl/protocol/codec.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

SafetyLimits safety_limits_from_config(const ControllerConfig& config) {
  SafetyLimits limits;
  limits.encoder_timeout_cycles = config.safety.encoder_timeout_cycles;
  limits.following_error_limit = config.safety.following_error_limit;
  limits.following_error_warning = config.safety.following_error_warning;
  limits.force_limit = config.feedback.force_limit;
  return limits;
}

MachineSettings machine_settings_from_config(const ControllerConfig& config,
                                             double start_position) {
  MachineSettings m;
  m.stop_bounds = config.trajectory;
  m.hold_cycles = static_cast<std::int64_t>(std::llround(config.stop.hold_s * config.loop.rate_hz));
  m.enable_confirm_cycles = config.safety.enable_confirm_cycles;
  m.disable_confirm_cycles = config.safety.disable_confirm_cycles;
  // Never below half an encoder count: closer than that the encoder cannot tell.
  m.start_tolerance =
      std::max(config.start.position_tolerance, 0.5 / std::fabs(config.encoder.counts_per_meter));
  m.start_position = start_position;
  m.travel_min = config.limits.position_min;
  m.travel_max = config.limits.position_max;
  m.standstill_velocity = config.start.standstill_velocity;
  m.learn_commanded_motion = config.learning.from_commanded_motion;
  return m;
}

RtLoopSettings rt_loop_settings(const ControllerConfig& config) {
  RtLoopSettings s;
  s.clock = config.loop.clock;
  s.period_ns = static_cast<std::int64_t>(std::llround(1e9 / config.loop.rate_hz));
  s.rx_window_ns = static_cast<std::int64_t>(std::llround(config.loop.rx_window_us * 1e3));
  s.clock_sync = config.loop.clock_sync;
  s.pll = clock_pll_params(s.period_ns,
                           static_cast<std::int64_t>(std::llround(config.loop.rx_phase_us * 1e3)));
  s.node_id = config.can.node_id;
  s.fd = config.can.fd;
  s.scaling = frame_scaling(config);
  s.max_frame_age_ns = static_cast<std::int64_t>(
      std::llround(config.safety.max_frame_age_periods * static_cast<double>(s.period_ns)));
  s.max_consecutive_overruns = config.safety.max_consecutive_overruns;
  // The loop restarts the peer's silence after each of its own stalls (rt_cycle_encoder_clock),
  // so a stopped process (an in-process drive stops with it) is not a lost peer.
  s.peer_timeout_ns = static_cast<std::int64_t>(std::llround(config.safety.peer_timeout_s * 1e9));
  s.max_consecutive_tx_failures = std::max(1, config.drive.command_timeout_cycles);
  s.enable_on_start = config.start.enable == StartParams::Enable::kOnStart;
  return s;
}

FrameScaling frame_scaling(const ControllerConfig& config) {
  FrameScaling s;
  s.counts_per_meter = config.encoder.counts_per_meter;
  s.newton_per_count = config.actuator.newton_per_count;
  s.offset_m = config.encoder.offset_m;
  return s;
}

const std::string& rx_interface(const CanParams& can) {
  return can.rx_interface.empty() ? can.interface : can.rx_interface;
}

const std::string& tx_interface(const CanParams& can) {
  return can.tx_interface.empty() ? can.interface : can.tx_interface;
}

CanBusFormat can_bus_format(const CanParams& can) {
  CanBusFormat f;
  f.fd = can.fd;
  f.brs = can.brs;
  f.bitrate = static_cast<double>(can.bitrate);
  f.data_bitrate = static_cast<double>(can.data_bitrate);
  return f;
}

namespace {

BusFrame bus_frame(const char* name, const CanBusFormat& format) {
  BusFrame f;
  f.name = name;
  f.payload_bytes = kProtocolPayloadLength;
  f.bits = frame_bits(format, f.payload_bytes, Stuffing::kNone);
  f.bits_worst = frame_bits(format, f.payload_bytes, Stuffing::kWorstCase);
  f.time_s = frame_time_s(format, f.bits);
  f.time_worst_s = frame_time_s(format, f.bits_worst);
  return f;
}

BusBudget budget(std::string interface, std::string key, std::vector<BusFrame> frames,
                 double rate_hz) {
  BusBudget b;
  b.interface = std::move(interface);
  b.key = std::move(key);
  b.frames = std::move(frames);
  for (const BusFrame& f : b.frames) {
    b.load += f.time_s * rate_hz;
    b.load_worst += f.time_worst_s * rate_hz;
  }
  return b;
}

std::string percent(double share) {
  return schema::approx(std::round(share * 1.0e4) / 1.0e2) + " %";
}

std::string micros(double seconds) {
  return schema::approx(seconds * 1.0e6) + " us";
}

}  // namespace

std::vector<BusBudget> bus_budgets(const ControllerConfig& config) {
  const CanParams& can = config.can;
  const CanBusFormat format = can_bus_format(can);
  const double rate = config.loop.rate_hz;
  const BusFrame encoder = bus_frame("encoder", format);
  const BusFrame actuator = bus_frame("actuator", format);
  const std::string rx_key = can.rx_interface.empty() ? "can.interface" : "can.rx_interface";
  const std::string tx_key = can.tx_interface.empty() ? "can.interface" : "can.tx_interface";
  if (rx_interface(can) == tx_interface(can)) {
    return {budget(rx_interface(can), rx_key, {encoder, actuator}, rate)};
  }
  return {budget(rx_interface(can), rx_key, {encoder}, rate),
          budget(tx_interface(can), tx_key, {actuator}, rate)};
}

std::string describe_bus_load(const BusBudget& b, const ControllerConfig& config) {
  const CanParams& can = config.can;
  std::string frames;
  for (const BusFrame& f : b.frames) {
    if (!frames.empty()) frames += " + ";
    frames += f.name + " frame (" + std::to_string(f.payload_bytes) + " bytes, " +
              std::to_string(f.bits_worst.nominal) + " nominal + " +
              std::to_string(f.bits_worst.data) + " data bits) " + micros(f.time_worst_s);
  }
  return "bus " + b.interface + " (" + b.key + ") needs " + percent(b.load_worst) + " of each " +
         micros(config.loop.sample_time()) + " cycle in the worst case of bit stuffing (" +
         percent(b.load) + " without): " + frames + " at can.fd " + (can.fd ? "true" : "false") +
         ", can.brs " + (can.brs ? "true" : "false") + ", can.bitrate " +
         std::to_string(can.bitrate) + " bit/s, can.data_bitrate " +
         std::to_string(can.data_bitrate) + " bit/s, loop.rate_hz " +
         schema::num(config.loop.rate_hz) + " Hz";
}

std::string bus_load_warning(const BusBudget& b, const ControllerConfig& config) {
  if (!(b.load_worst > kBusLoadWarning)) return {};
  return describe_bus_load(b, config) + "; above " + schema::num(kBusLoadWarning * 100.0) +
         " % little is left for error frames, retransmissions and other traffic (docs/bus.md)";
}

bool in_process_interface(const std::string& interface) {
  constexpr std::string_view kPrefix = "virtual";
  if (interface.rfind(kPrefix, 0) != 0) return false;
  return std::all_of(interface.begin() + static_cast<std::ptrdiff_t>(kPrefix.size()),
                     interface.end(), [](char c) { return c >= '0' && c <= '9'; });
}

bool zero_time_interface(const std::string& interface) {
  return in_process_interface(interface) || interface.rfind("vcan", 0) == 0;
}

double transport_delay_s(const ControllerConfig& config) {
  const CanParams& can = config.can;
  const bool rx_zero = zero_time_interface(rx_interface(can));
  const bool tx_zero = zero_time_interface(tx_interface(can));
  if (rx_zero && tx_zero) return 0.0;
  const CanBusFormat format = can_bus_format(can);
  const auto worst_time = [&](bool zero) {
    if (zero) return 0.0;
    return frame_time_s(format, frame_bits(format, kProtocolPayloadLength, Stuffing::kWorstCase));
  };
  const double phase_s =
      config.loop.clock == LoopParams::Clock::kTimer ? config.loop.rx_phase_us * 1.0e-6 : 0.0;
  return worst_time(rx_zero) + phase_s + worst_time(tx_zero);
}

PlantParams with_transport_delay(PlantParams plant, const ControllerConfig& config) {
  plant.delay_samples += transport_delay_s(config) * config.loop.rate_hz;
  return plant;
}

}  // namespace stagectl
