#pragma once
// An in-process CAN bus with the CanTransport interface, for `can.interface: virtual`: the
// daemon's loop and the embedded emulator thread talk through it on a machine without CAN.
//
// Semantics (chosen to match a SocketCAN raw socket on vcan):
// - A frame sent on one endpoint is delivered to every *other* open endpoint whose receive
//   filter matches its identifier (never back to the sender), in send order per sender.
// - Error frames (CanFrame::error) are delivered to every other endpoint, where rt_receive
//   decodes and counts them (TransportCounters::error_frames, bus_off, ...) and does not return
//   them, exactly as SocketCanTransport does.
// - Each endpoint has a preallocated bounded queue. When it is full the frame is dropped for
//   that endpoint and counted in its rx_dropped; the send still succeeds (as on a real bus,
//   where a slow reader does not stall the sender).
// - rx_timestamp_ns is CLOCK_MONOTONIC at the time the frame was sent (it entered the queue).
// - rt_link_state() follows the error frames received as SocketCanTransport's does
//   (link_state_after_error_frame), and the test hooks below; it starts kOk.
//
// Test hooks (for in-process tests of how the daemon reacts to link faults; production code
// never calls them): inject_link_state sets an endpoint's link state as if the controller or
// the kernel had reported it; inject_send_failure makes its rt_send fail with a given status
// (the frame is not delivered; kQueueFull counts as tx_queue_full, other failures as
// tx_errors) until called again with TxStatus::kOk; inject_receive_failure does the same for
// rt_receive (kTimeout included: the endpoint hears nothing, its queue keeps filling). The two
// are independent: a test that wants "bus-off and nothing gets through" sets both. Any thread;
// they take effect at the endpoint's next rt_* call. The bus-wide forms act on every endpoint
// opened so far (later ones start clean); the static forms on one endpoint, and return false
// for a transport that is not a virtual endpoint.
//
// Thread contract: open_endpoint may be called from any thread at any time (it locks and
// allocates). Each endpoint is used by one thread at a time; different endpoints may be used
// concurrently from different threads. rt_send/rt_receive never allocate, lock, throw or log;
// a waiting rt_receive sleeps on a futex with a timeout (the only syscalls are futex and the
// clock). Endpoints may outlive the VirtualBus object (they share its state).

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "stagectl/can/transport.hpp"

namespace stagectl {

namespace detail {
struct VirtualBusState;
}

struct VirtualEndpointOptions {
  // Identifiers to receive (compared with CanFrame::id); empty: every data frame.
  std::vector<std::uint32_t> receive_ids;
  // Rounded up to a power of two; ≥ 2.
  std::size_t queue_capacity = 1024;
  std::string name;  // for diagnostics only
};

class VirtualBus {
 public:
  // Endpoints opened over the bus's lifetime (slots are not reused, so that a sender never
  // races with a slot being recycled).
  static constexpr std::size_t kMaxEndpoints = 64;

  VirtualBus();
  ~VirtualBus();
  VirtualBus(const VirtualBus&) = delete;
  VirtualBus& operator=(const VirtualBus&) = delete;

  // Throws std::invalid_argument for a bad capacity, std::length_error when kMaxEndpoints
  // endpoints have been opened.
  std::unique_ptr<CanTransport> open(const VirtualEndpointOptions& options);
  std::unique_ptr<CanTransport> open_endpoint(std::vector<std::uint32_t> receive_ids,
                                              std::size_t queue_capacity = 1024);
  // Endpoints currently open.
  std::size_t open_endpoints() const;

  // Test hooks (see the top of this file).
  void inject_link_state(LinkState state);
  void inject_send_failure(TxStatus status);
  void inject_receive_failure(RxStatus status);
  static bool inject_link_state(CanTransport& endpoint, LinkState state);
  static bool inject_send_failure(CanTransport& endpoint, TxStatus status);
  static bool inject_receive_failure(CanTransport& endpoint, RxStatus status);

 private:
  std::shared_ptr<detail::VirtualBusState> state_;
};

}  // namespace stagectl
