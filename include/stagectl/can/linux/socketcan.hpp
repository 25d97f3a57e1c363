#pragma once
// CanTransport over a Linux SocketCAN raw socket (can0, vcan0, ...).
//
// - CAN_RAW_FD_FRAMES when fd; frames go out as CAN FD when CanFrame::fd is set (with
//   CANFD_BRS when bit_rate_switch is set; encode_encoder/encode_actuator set both for fd),
//   otherwise as classic frames. A classic-mode socket sends an 8-byte FD frame as classic.
// - Kernel filters (CAN_RAW_FILTER) on the identifiers to receive, so the loop never wakes for
//   foreign traffic. The mask leaves out the EFF/RTR flag bits: extended or remote frames that
//   carry our identifier still arrive, so the classifier can count them as wrong flags.
// - CAN_RAW_ERR_FILTER for all error classes: error frames are decoded and counted
//   (error_frames, bus_off, error_passive, controller_problems) and never returned.
// - SO_RXQ_OVFL: rx_dropped is the kernel's count of frames dropped on this socket's receive
//   queue. SO_TIMESTAMPNS: the kernel RX time, converted to CLOCK_MONOTONIC.
// - A small SO_SNDBUF on a non-blocking socket: a full TX queue shows up as EAGAIN (or ENOBUFS
//   from the device queue), counted as tx_queue_full and returned as kQueueFull; never blocks.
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

struct SocketCanOptions {
  std::string interface = "vcan0";
  bool fd = true;
  std::vector<std::uint32_t> receive_ids;  // kernel filter; empty: every data frame
  bool error_frames = true;                // CAN_RAW_ERR_FILTER for all classes
  int send_buffer_bytes = 0;               // SO_SNDBUF request; 0: the kernel's minimum
  int receive_buffer_bytes = 0;            // SO_RCVBUF request; 0: the kernel default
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
  TransportCounters counters() const override;

  int native_handle() const noexcept { return fd_; }
  const std::string& interface() const noexcept { return options_.interface; }
  bool fd_mode() const noexcept { return options_.fd; }
  // The SO_SNDBUF the kernel granted (it doubles and clamps the request).
  int send_buffer_bytes() const noexcept { return send_buffer_bytes_; }

  // True when this kernel can open a CAN raw socket at all (socket(PF_CAN) works); otherwise
  // *reason (when non-null) says why. Does not check any interface.
  static bool kernel_supports_can(std::string* reason = nullptr);
  // True when `interface` exists, is up, and a raw CAN socket can be bound to it (and, for fd,
  // its MTU is 72); otherwise *reason says why.
  static bool interface_usable(const std::string& interface, bool fd,
                               std::string* reason = nullptr);

 private:
  RxStatus read_one(CanFrame& frame, std::int64_t* rx_timestamp_ns) noexcept;

  SocketCanOptions options_;
  int fd_ = -1;
  int send_buffer_bytes_ = 0;
  std::uint32_t last_kernel_drops_ = 0;

  // recvmsg buffers, preallocated (rt_receive allocates nothing).
  alignas(8) unsigned char frame_buffer_[72] = {};
  alignas(8) unsigned char control_buffer_[128] = {};

  std::atomic<std::uint64_t> tx_frames_{0}, tx_queue_full_{0}, tx_errors_{0}, rx_frames_{0},
      rx_errors_{0}, rx_dropped_{0}, error_frames_{0}, bus_off_{0}, error_passive_{0},
      controller_problems_{0};
};

}  // namespace stagectl
