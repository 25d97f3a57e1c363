#pragma once
// The stagectl frame protocol v2 (docs/protocol.md): 11-bit identifiers, 8-byte little-endian
// payloads, CAN FD with bit-rate switching or classic CAN. The messages the frames carry.
// v2 (40-bit position, 16-bit sequence) is incompatible with v1 (48-bit position, 8-bit
// sequence).

#include <cstdint>

namespace stagectl {

inline constexpr std::uint32_t kEncoderBaseId = 0x180;
inline constexpr std::uint32_t kActuatorBaseId = 0x200;

struct EncoderStatus {
  static constexpr std::uint8_t kEncoderFault = 1u << 0;
  static constexpr std::uint8_t kDriveFault = 1u << 1;
  static constexpr std::uint8_t kDriveEnabled = 1u << 2;
};

struct EncoderMessage {
  std::int64_t position_counts = 0;  // signed 40-bit
  std::uint16_t sequence = 0;        // +1 per sample, wraps 65535 → 0
  std::uint8_t status = 0;           // EncoderStatus bits
};

struct ActuatorMessage {
  std::int32_t force_counts = 0;
  std::uint16_t sequence = 0;  // the encoder frame this force was computed from
  bool enable = false;
};

enum class DecodeStatus : std::uint8_t {
  kOk = 0,
  kWrongId,
  kWrongLength,
  kWrongFlags,  // extended, remote or error frame on our ID
  kReservedBits,
};

}  // namespace stagectl
