#pragma once
// CanTransport over a Linux SocketCAN raw socket (can0, vcan0, ...).
//
// - CAN_RAW_FD_FRAMES when fd; frames go out as CAN FD when CanFrame::fd is set (with
//   CANFD_BRS when bit_rate_switch is set; encode_encoder/encode_actuator set both for fd),
//   otherwise as classic frames. A classic-mode socket sends an 8-byte FD frame as classic.
// - Kernel filters (CAN_RAW_FILTER) on the identifiers to receive, so the loop never wakes for
//   foreign traffic. The mask leaves out the EFF/RTR flag bits: extended or remote frames that
//   carry our identifier still arrive, so the classifier can count them as wrong flags.
// - CAN_RAW_ERR_FILTER for the classes the link state needs (kSocketCanErrorClasses): error
//   frames are decoded and counted (error_frames, bus_off, error_passive, controller_problems,
//   restarts), move rt_link_state() (link_state_after_error_frame) and are never returned.
// - errno: ENETDOWN (interface down) and ENODEV/ENXIO (interface gone) move rt_link_state()
//   (link_state_after_errno) and come back as TxStatus/RxStatus kNetDown / kNoDevice.
// - SO_RXQ_OVFL: rx_dropped is the kernel's count of frames dropped on this socket's receive
//   queue. SO_TIMESTAMPNS: the kernel RX time, converted to CLOCK_MONOTONIC (the offset is
//   read again every 10 ms of stamps, or at once when they jump back or ahead).
// - The smallest SO_SNDBUF on a non-blocking socket: a full TX queue shows up as EAGAIN (or
//   ENOBUFS from the device queue), counted as tx_queue_full and returned as kQueueFull; never
//   blocks. Few frames can wait in the kernel, so few stale ones can go out after a bus-off
//   (docs/service.md, "TX queue"); limits() reports the granted SO_SNDBUF and the
//   interface's txqueuelen.
//
// Thread contract: as CanTransport; one thread uses a given instance (the receive buffers are
// members). counters() from any thread. Construction throws std::runtime_error with the errno
// text and a hint on how to fix it.

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "stagectl/can/transport.hpp"

namespace stagectl {

// The error classes CAN_RAW_ERR_FILTER lets through: controller state (kController: warning,
// passive, active), bus-off, restart, and the informative TX timeout / no ACK / transceiver
// classes. Left out: protocol violations, bus errors and lost arbitration, which a driver with
// berr-reporting emits once per bad bit or lost arbitration: a flood the loop would wade through
// every cycle on a noisy bus without learning anything the controller state does not say.
inline constexpr std::uint32_t kSocketCanErrorClasses =
    CanErrorClass::kController | CanErrorClass::kBusOff | CanErrorClass::kRestarted |
    CanErrorClass::kTxTimeout | CanErrorClass::kNoAck | CanErrorClass::kTransceiver;

// The link-state machine, pure (no socket), so that it is tested on machines without CAN.
// kNoDevice is sticky in all three. After an error frame: bus-off → kBusOff; otherwise a
// restart, or a controller report of error-active or warning (the state decreased below
// passive) → kOk, then RX/TX passive → kErrorPassive; other classes leave the state alone.
LinkState link_state_after_error_frame(LinkState current, const CanErrorInfo& info) noexcept;
// After a failed send or receive: ENETDOWN → kNetDown, ENODEV/ENXIO → kNoDevice, other errno
// values leave the state alone.
LinkState link_state_after_errno(LinkState current, int err) noexcept;
// After a send or receive that worked: kNetDown clears (the interface is up again); bus-off
// and error-passive clear only through error frames.
LinkState link_state_after_success(LinkState current) noexcept;
// The status a failed send / receive with this errno returns.
TxStatus tx_status_for_errno(int err) noexcept;
RxStatus rx_status_for_errno(int err) noexcept;

struct SocketCanOptions {
  std::string interface = "vcan0";
  bool fd = true;
  std::vector<std::uint32_t> receive_ids;  // kernel filter; empty: every data frame
  bool error_frames = true;      // CAN_RAW_ERR_FILTER for kSocketCanErrorClasses; false: none (no
                                 // bus-off or error-passive in rt_link_state())
  int send_buffer_bytes = 0;     // SO_SNDBUF request; 0: the kernel's minimum
  int receive_buffer_bytes = 0;  // SO_RCVBUF request; 0: the kernel default
};

class SocketCanTransport final : public CanTransport {
 public:
  explicit SocketCanTransport(const SocketCanOptions& options);
  SocketCanTransport(const std::string& interface, bool fd, std::vector<std::uint32_t> receive_ids);
  ~SocketCanTransport() override;
  SocketCanTransport(const SocketCanTransport&) = delete;
  SocketCanTransport& operator=(const SocketCanTransport&) = delete;

  TxStatus rt_send(const CanFrame& frame) noexcept override;
  RxStatus rt_receive(CanFrame& frame, std::int64_t timeout_ns,
                      std::int64_t* rx_timestamp_ns = nullptr) noexcept override;
  LinkState rt_link_state() const noexcept override {
    return link_state_.load(std::memory_order_relaxed);
  }
  TransportCounters counters() const override;
  TransportLimits limits() const override { return {send_buffer_bytes_, tx_queue_length_}; }

  int native_handle() const noexcept { return fd_; }
  const std::string& interface() const noexcept { return options_.interface; }
  bool fd_mode() const noexcept { return options_.fd; }
  // The SO_SNDBUF the kernel granted (it doubles and clamps the request).
  int send_buffer_bytes() const noexcept { return send_buffer_bytes_; }
  // The interface's txqueuelen at construction (SIOCGIFTXQLEN; 0 if unknown).
  int tx_queue_length() const noexcept { return tx_queue_length_; }

  // True when this kernel can open a CAN raw socket at all (socket(PF_CAN) works); otherwise
  // *reason (when non-null) says why. Does not check any interface.
  static bool kernel_supports_can(std::string* reason = nullptr);
  // True when `interface` exists, is up, and a raw CAN socket can be bound to it (and, for fd,
  // its MTU is 72); otherwise *reason says why.
  static bool interface_usable(const std::string& interface, bool fd,
                               std::string* reason = nullptr);

 private:
  RxStatus read_one(CanFrame& frame, std::int64_t* rx_timestamp_ns) noexcept;
  // CLOCK_REALTIME − CLOCK_MONOTONIC for a frame stamped at stamp_realtime: read afresh when the
  // stamps leave a kOffsetRefreshNs window (or go back), else the last reading.
  std::int64_t realtime_offset(std::int64_t stamp_realtime) noexcept;
  void set_link_state(LinkState next) noexcept;

  SocketCanOptions options_;
  int fd_ = -1;
  int send_buffer_bytes_ = 0;
  int tx_queue_length_ = 0;
  // Written by the endpoint's thread only (inside rt_send/rt_receive); atomic so that a
  // supervisor may peek at it too.
  std::atomic<LinkState> link_state_{LinkState::kOk};
  std::uint32_t last_kernel_drops_ = 0;
  // rt_receive with a timeout: read before waiting (the last such receive found a frame queued)
  // or wait first. Only the order of the system calls depends on it, never the result.
  bool read_first_ = true;
  // A ppoll that returns sooner than this after its call did not wait for the frame (its own
  // kernel time is a few µs, any real wait includes the peer's turn).
  static constexpr std::int64_t kImmediateNs = 20'000;
  // The realtime→monotonic offset (realtime_offset) and the stamp it was read at.
  static constexpr std::int64_t kOffsetRefreshNs = 10'000'000;
  std::int64_t realtime_offset_ns_ = 0;
  std::int64_t offset_stamp_ns_ = 0;

  // recvmsg buffers, preallocated (rt_receive allocates nothing).
  alignas(8) unsigned char frame_buffer_[72] = {};
  alignas(8) unsigned char control_buffer_[128] = {};

  std::atomic<std::uint64_t> tx_frames_{0}, tx_queue_full_{0}, tx_errors_{0}, rx_frames_{0},
      rx_errors_{0}, rx_dropped_{0}, error_frames_{0}, bus_off_{0}, error_passive_{0},
      controller_problems_{0}, restarts_{0}, link_changes_{0};
};

}  // namespace stagectl
