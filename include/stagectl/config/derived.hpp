#pragma once
// Component settings derived from the validated configuration (more than one key feeds each).
// Pure; runs at start-up, never on the loop thread.

#include <string>
#include <vector>

#include "stagectl/can/bus_timing.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/scaling.hpp"

namespace stagectl {

// The limits from the configuration (safety.*, feedback.force_limit, loop.rate_hz).
// Throws std::invalid_argument on a non-positive timeout.
SafetyLimits safety_limits_from_config(const ControllerConfig& config);

// The frames' scaling (encoder.counts_per_meter, encoder.offset_m, actuator.newton_per_count):
// the loop, the embedded emulator and `stagectl sim` all take it from here.
FrameScaling frame_scaling(const ControllerConfig& config);

// ---- The CAN bus budget (docs/bus.md) ---------------------------------------------------
// The encoder frames go on can.rx_interface, the actuator frames on can.tx_interface; an empty
// one is can.interface. The same name on both: one bus carries both frames each cycle.

// A bus's share of each loop period: refused above kBusLoadLimit, warned above
// kBusLoadWarning, both in the worst case of bit stuffing. 70 % is the usual design rule for
// CAN networks: it leaves room for error frames and their retransmission, other traffic and
// the jitter of the sender's cycle.
inline constexpr double kBusLoadLimit = 1.0;
inline constexpr double kBusLoadWarning = 0.7;

// The interface the encoder frames arrive on / the actuator frames leave on.
const std::string& rx_interface(const CanParams& can);
const std::string& tx_interface(const CanParams& can);

// An in-process bus: `virtual`, can.interface's with the embedded emulator, or `virtual`
// followed by digits (`virtual1`), another in-process bus beside it, for can.rx_interface or
// can.tx_interface, so that each direction has a bus of its own as on two real interfaces.
bool in_process_interface(const std::string& interface);

// The frame format and bit rates of can.fd, can.brs, can.bitrate, can.data_bitrate.
CanBusFormat can_bus_format(const CanParams& can);

// One frame a bus carries each cycle.
struct BusFrame {
  std::string name;       // "encoder" or "actuator"
  int payload_bytes = 0;  // kProtocolPayloadLength
  FrameBits bits;         // without dynamic stuffing
  FrameBits bits_worst;   // with worst-case stuffing
  double time_s = 0.0;
  double time_worst_s = 0.0;
};

struct BusBudget {
  std::string interface;  // the bus's interface name
  std::string key;        // the key naming it: can.interface, can.rx_interface, can.tx_interface
  std::vector<BusFrame> frames;  // the frames of one cycle, encoder first
  double load = 0.0;             // share of each loop period without stuffing
  double load_worst = 0.0;       // with worst-case stuffing: what the limits apply to
};

// One budget per bus: one when both directions share it, else the rx bus, then the tx bus.
// Throws std::invalid_argument for bit rates or a loop rate that are not > 0.
std::vector<BusBudget> bus_budgets(const ControllerConfig& config);

// "bus can0 (can.interface) needs 96.25 % of each 100 us cycle …": the load, the frames and
// every key it depends on, for the refusal and the warnings.
std::string describe_bus_load(const BusBudget& budget, const ControllerConfig& config);
// The warning of check-config and of the daemon's start for a bus above kBusLoadWarning;
// empty at or below it.
std::string bus_load_warning(const BusBudget& budget, const ControllerConfig& config);

// The transport delay [s]: from the encoder's sample to the force at the drive,
//   worst-case encoder frame time on the rx bus
//   + loop.rx_phase_us (loop.clock timer: the deadline waits this long after the frame)
//   + worst-case actuator frame time on the tx bus.
// The in-process bus (can.interface virtual) and vcan interfaces (names starting with "vcan")
// carry frames in zero time: a frame on one counts 0, and when both directions use such
// interfaces the whole delay is 0 (a test set-up has the host's real delay; a model of it must
// not add another).
double transport_delay_s(const ControllerConfig& config);

// True for the in-process bus and vcan interfaces (see transport_delay_s).
bool zero_time_interface(const std::string& interface);

// The plant with the transport delay added to its actuator delay: delay_samples +=
// transport_delay_s(config) · loop.rate_hz (for the loop analysis with the bus).
PlantParams with_transport_delay(PlantParams plant, const ControllerConfig& config);

}  // namespace stagectl
