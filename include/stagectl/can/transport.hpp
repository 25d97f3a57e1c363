#pragma once
// The CAN transport the real-time loop and the emulator talk through: a SocketCAN raw socket
// (stagectl/can/linux/socketcan.hpp) or the in-process virtual bus
// (stagectl/can/linux/virtual_bus.hpp). Thread contract: one thread sends and receives on a given
// endpoint; rt_* calls never allocate, never lock, never throw, never log.

#include <cstdint>
#include <string_view>

#include "stagectl/can/frame.hpp"

namespace stagectl {

// The state of the link under the transport, as the transport last saw it (error frames from
// the controller, errno from the socket). Safety acts on it: the loop cannot close through a
// link that is not kOk.
enum class LinkState : std::uint8_t {
  kOk = 0,        // error-active (or warning): frames flow
  kErrorPassive,  // the controller's RX or TX error counter passed 127: frames still flow, but
                  // the bus is sick (a missing terminator, a node hammering error frames)
  kBusOff,        // the controller left the bus (TX error counter past 255); until it restarts
                  // (restart-ms, docs/service.md) nothing goes out
  kNetDown,       // the interface is down (ENETDOWN); clears when a send or receive works again
  kNoDevice,      // the interface went away (ENODEV/ENXIO, e.g. a USB adapter unplugged);
                  // sticky: the socket is unbound and never recovers, the process must restart
};

constexpr std::string_view link_state_name(LinkState state) noexcept {
  switch (state) {
    case LinkState::kOk:
      return "ok";
    case LinkState::kErrorPassive:
      return "error_passive";
    case LinkState::kBusOff:
      return "bus_off";
    case LinkState::kNetDown:
      return "net_down";
    case LinkState::kNoDevice:
      return "no_device";
  }
  return "unknown";
}

// Every status other than kOk / kFrame / kTimeout is a failure, counted in tx_errors /
// rx_errors. kNetDown and kNoDevice say why (rt_link_state() then reports the same); kError is
// any other failure (a frame the transport refuses, an unexpected errno).
enum class TxStatus : std::uint8_t { kOk = 0, kQueueFull, kError, kNetDown, kNoDevice };
enum class RxStatus : std::uint8_t { kFrame = 0, kTimeout, kError, kNetDown, kNoDevice };

// The transport counters, one line each (name, meaning: the metrics' HELP text);
// TransportCounters holds them and visit() hands them to the JSON summaries under these names.
#define STAGECTL_TRANSPORT_COUNTERS(X)                                              \
  X(tx_frames, "frames handed to the kernel / bus")                                 \
  X(tx_queue_full, "sends refused because the TX queue was full (EAGAIN, ENOBUFS)") \
  X(tx_errors, "failed sends of any other kind")                                    \
  X(rx_frames, "data frames received")                                              \
  X(rx_errors, "failed receives")                                                   \
  X(rx_dropped, "SO_RXQ_OVFL (kernel drop count) or virtual overflow")              \
  X(error_frames, "CAN error frames received (any class let through)")              \
  X(bus_off, "error frames reporting bus-off")                                      \
  X(error_passive, "error frames reporting RX or TX error-passive")                 \
  X(controller_problems, "error frames of the controller class")                    \
  X(restarts, "error frames reporting a controller restart after bus-off")          \
  X(link_changes, "changes of rt_link_state()")

struct TransportCounters {
#define STAGECTL_X(name, doc) std::uint64_t name = 0;
  STAGECTL_TRANSPORT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // f(name, value) for every counter, in the order above.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(name, doc) f(#name, name);
    STAGECTL_TRANSPORT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
  // f(name, doc, value) likewise, with what the counter counts.
  template <typename F>
  void visit_documented(F&& f) const {
#define STAGECTL_X(name, doc) f(#name, doc, name);
    STAGECTL_TRANSPORT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
};

// Queue sizes the transport runs with, for the start-up log and the summary (0: not applicable
// or unknown).
struct TransportLimits {
  int send_buffer_bytes = 0;  // SO_SNDBUF the kernel granted (docs/service.md, "TX queue")
  int tx_queue_length = 0;    // the interface's txqueuelen (frames)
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
  // The newest link state, from the error frames and errno values seen by rt_send/rt_receive
  // so far (it changes only inside them). Loop thread (the thread using the endpoint).
  virtual LinkState rt_link_state() const noexcept = 0;
  // A snapshot of the counters; safe from any thread (relaxed atomics inside).
  virtual TransportCounters counters() const = 0;
  // Fixed after construction; any thread.
  virtual TransportLimits limits() const { return {}; }
};

}  // namespace stagectl
