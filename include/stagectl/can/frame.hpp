#pragma once
// A CAN or CAN FD frame as the core sees it, independent of the Linux struct layout, and the
// SocketCAN error-frame layout. Pure: no Linux headers, no I/O. The Linux transports live in
// stagectl/can/linux/.

#include <cstdint>

namespace stagectl {

// A CAN or CAN FD frame independent of the Linux struct layout.
struct CanFrame {
  std::uint32_t id = 0;     // 11-bit identifier (no flags)
  std::uint8_t length = 0;  // payload bytes
  bool fd = false;          // CAN FD frame
  bool bit_rate_switch = false;
  bool extended = false;  // 29-bit identifier
  bool remote = false;    // RTR (classic only)
  bool error = false;     // error frame
  std::uint8_t data[64] = {};
};

// Payload lengths a frame can carry: 0..8 classic; 0..8, 12, 16, 20, 24, 32, 48, 64 CAN FD
// (the DLC codes). Transports refuse other lengths rather than let a controller pad them.
constexpr bool valid_payload_length(std::uint8_t length, bool fd) noexcept {
  if (length <= 8) return true;
  if (!fd) return false;
  return length == 12 || length == 16 || length == 20 || length == 24 || length == 32 ||
         length == 48 || length == 64;
}

// ---- CAN error frames ---------------------------------------------------------------------
// The SocketCAN error-frame layout (linux/can/error.h), restated here so that the core needs
// no Linux headers; src/can/linux/socketcan.cpp static_asserts that the values agree.
// CanFrame::id carries the error class bits (without CAN_ERR_FLAG), data[1] the controller
// status.

struct CanErrorClass {
  static constexpr std::uint32_t kTxTimeout = 0x001;
  static constexpr std::uint32_t kLostArbitration = 0x002;
  static constexpr std::uint32_t kController = 0x004;
  static constexpr std::uint32_t kProtocol = 0x008;
  static constexpr std::uint32_t kTransceiver = 0x010;
  static constexpr std::uint32_t kNoAck = 0x020;
  static constexpr std::uint32_t kBusOff = 0x040;
  static constexpr std::uint32_t kBusError = 0x080;
  static constexpr std::uint32_t kRestarted = 0x100;
};
struct CanControllerStatus {  // data[1] when kController is set
  static constexpr std::uint8_t kRxOverflow = 0x01;
  static constexpr std::uint8_t kTxOverflow = 0x02;
  static constexpr std::uint8_t kRxWarning = 0x04;
  static constexpr std::uint8_t kTxWarning = 0x08;
  static constexpr std::uint8_t kRxPassive = 0x10;
  static constexpr std::uint8_t kTxPassive = 0x20;
  static constexpr std::uint8_t kActive = 0x40;  // back to error-active
};

struct CanErrorInfo {
  bool is_error_frame = false;
  bool bus_off = false;
  bool error_passive = false;       // controller reports RX or TX error-passive
  bool controller_problem = false;  // kController class set (any controller status)
  bool restarted = false;
  std::uint32_t error_class = 0;
  std::uint8_t controller_status = 0;
};
CanErrorInfo decode_error_frame(const CanFrame& frame) noexcept;

}  // namespace stagectl
