#pragma once
// The CAN transport the real-time loop and the emulator talk through: a SocketCAN raw socket
// (stagectl/can/linux/socketcan.hpp) or the in-process virtual bus
// (stagectl/can/linux/virtual_bus.hpp). Thread contract: one thread sends and receives on a given
// endpoint; rt_* calls never allocate, never lock, never throw, never log.

#include <cstdint>
#include <string_view>

#include "stagectl/can/frame.hpp"

namespace stagectl {

enum class TxStatus : std::uint8_t { kOk = 0, kQueueFull, kError };
enum class RxStatus : std::uint8_t { kFrame = 0, kTimeout, kError };

enum class LinkState : std::uint8_t { kOk = 0, kErrorPassive, kBusOff, kNetDown, kNoDevice };
std::string_view link_state_name(LinkState state);

struct TransportCounters {
  std::uint64_t tx_frames = 0;
  std::uint64_t tx_queue_full = 0;
  std::uint64_t tx_errors = 0;
  std::uint64_t rx_frames = 0;
  std::uint64_t rx_errors = 0;
  std::uint64_t rx_dropped = 0;    // SO_RXQ_OVFL (kernel drop count) or virtual overflow
  std::uint64_t error_frames = 0;  // CAN error frames (all classes)
  std::uint64_t bus_off = 0;
  std::uint64_t error_passive = 0;
  std::uint64_t controller_problems = 0;
};

class CanTransport {
 public:
  virtual ~CanTransport() = default;
  // Non-blocking send.
  virtual TxStatus rt_send(const CanFrame& frame) noexcept = 0;
  // Waits at most timeout_ns (0: poll) for one frame. rx_timestamp_ns gets the receive time
  // (CLOCK_MONOTONIC-comparable where available, else 0) when non-null.
  virtual RxStatus rt_receive(CanFrame& frame, std::int64_t timeout_ns,
                              std::int64_t* rx_timestamp_ns = nullptr) noexcept = 0;
  // A snapshot of the counters; safe from any thread (relaxed atomics inside).
  virtual TransportCounters counters() const = 0;
  virtual LinkState rt_link_state() const noexcept { return LinkState::kOk; }
};

}  // namespace stagectl
