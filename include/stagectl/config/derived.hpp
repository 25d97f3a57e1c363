#pragma once
// Component settings derived from the validated configuration (more than one key feeds each).
// Pure; runs at start-up, never on the loop thread.

#include <cstdint>
#include <string>
#include <vector>

#include "stagectl/can/bus_timing.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/control/clock_pll.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// ---- The settings of the loop's parts, from the configuration ----------------------------
// The translators of the configuration into the settings the servo session and the real-time
// loop run on, together: each setting struct is built only here, so that the configuration's
// schema (its one definition of each default) is the only place a default is written.

// The safety monitor's limits (safety.*, feedback.force_limit).
SafetyLimits safety_limits_from_config(const ControllerConfig& config);

// The machine around the servo loop (stagectl/session/loop_machine.hpp): its settings.
struct MachineSettings {
  MotionBounds stop_bounds{};      // trajectory: the stop profile's and the approach's bounds
  std::int64_t hold_cycles = 0;    // stop.hold_s in cycles
  int enable_confirm_cycles = 0;   // safety.enable_confirm_cycles
  int disable_confirm_cycles = 0;  // safety.disable_confirm_cycles
  // The stage is "at the profile's start" within start.position_tolerance (at least half an
  // encoder count); farther, the profile begins with an approach move.
  double start_tolerance = 0.0;
  double start_position = 0.0;  // the profile's start [m]
  // limits.position: an enable with the stage outside it is refused (the approach would be a
  // move from outside the travel; the profile itself was checked at load).
  double travel_min = 0.0;
  double travel_max = 0.0;
  // start.standstill_velocity: an enable is refused above it (moving_too_fast_to_enable).
  double standstill_velocity = 0.0;
  // learning.from_commanded_motion: commanded motion and the holds between motions are handed
  // to the learning side, not the start-up profile alone.
  bool learn_commanded_motion = false;
  // The run's, not the configuration's (session_machine_settings, SessionOptions): the profile
  // cycles of a finite run (0: no end), and whether a profile plays.
  std::int64_t end_cycle = 0;
  bool has_profile = true;
};
// The machine's settings for a profile that starts at start_position [m] (no end, a profile).
MachineSettings machine_settings_from_config(const ControllerConfig& config, double start_position);

// The real-time loop's settings (stagectl/runtime/rt_loop.hpp).
struct RtLoopSettings {
  LoopParams::Clock clock = LoopParams::Clock::kTimer;
  std::int64_t period_ns = 0;     // 1 / loop.rate_hz
  std::int64_t rx_window_ns = 0;  // loop.rx_window_us
  // Timer clock: the deadlines phase-locked to the encoder frames (kPll) or on the host's grid.
  LoopParams::ClockSync clock_sync = LoopParams::ClockSync::kPll;
  // The PLL (clock_pll_params(period_ns, rx_phase_us)): loop.rx_phase_us.
  ClockPllParams pll{};
  int node_id = 0;  // can.node_id
  bool fd = false;  // can.fd
  FrameScaling scaling{};
  // Disable frames sent at shutdown (zero force, enable = 0): the daemon's option, not a key.
  int shutdown_frames = 3;
  // Timer clock: a frame older than this is stale (safety.max_frame_age_periods).
  std::int64_t max_frame_age_ns = 0;
  // Timer clock: this many overruns in a row trip (safety.max_consecutive_overruns).
  int max_consecutive_overruns = 0;
  // Encoder clock: no frame from the drive for this long of the loop's own running time trips
  // peer_lost (safety.peer_timeout_s); 0: never.
  std::int64_t peer_timeout_ns = 0;
  // This many actuator frames in a row that the transport refuses trip tx_failure
  // (drive.command_timeout_cycles, at least 1: by then the drive has disabled itself).
  int max_consecutive_tx_failures = 0;
  // Enable at the first encoder frame (start.enable: on_start).
  bool enable_on_start = false;
  // Encoder clock, lockstep handover (RtLoop::set_lockstep_handover): a learning side that has
  // not consumed what it was given after this much of the loop's own waiting (its stalls, such
  // as SIGSTOP, left out) is dead: the loop trips learning_stalled and waits no more. Longer
  // than the supervisor's 2 s stall check, which freezes a slow learner (it then consumes by
  // discarding, and the wait ends) before this trips. Not a key.
  std::int64_t learner_wait_timeout_ns = 5'000'000'000;
};
RtLoopSettings rt_loop_settings(const ControllerConfig& config);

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
