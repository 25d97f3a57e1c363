// Frame bit times and bus load (bus_timing.hpp). The field widths are those the header lists,
// from include/linux/can/length.h; docs/bus.md adds them up for the protocol's frames.

#include "stagectl/can/bus_timing.hpp"

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "stagectl/can/frame.hpp"

namespace stagectl {

namespace {

// Classic header: SOF, identifier (11), RTR, IDE, r0, DLC (4).
constexpr int kClassicHeaderBits = 1 + 11 + 1 + 1 + 1 + 4;
// Classic CRC field: CRC (15), CRC delimiter. length.h stuffs the delimiter with the rest;
// for every classic length this gives the same count as stuffing up to the CRC's last bit,
// since L − 1 = 34 + 8n is never a multiple of 4.
constexpr int kClassicCrcFieldBits = 15 + 1;
// CAN FD header up to and including BRS: SOF, identifier (11), RRS, IDE, FDF, res, BRS.
constexpr int kFdArbitrationBits = 1 + 11 + 1 + 1 + 1 + 1 + 1;
// The rest of the CAN FD header, in the data phase with BRS: ESI, DLC (4).
constexpr int kFdControlBits = 1 + 4;
// CAN FD CRC field without the delimiter: stuff count (4), CRC, one fixed stuff bit before
// the stuff count and one after every four bits: 6 with CRC17 (0..16 bytes), 7 with CRC21.
constexpr int kFdCrc17Bits = 4 + 17 + 6;
constexpr int kFdCrc21Bits = 4 + 21 + 7;
constexpr int kCrcDelimiterBits = 1;
// After the CRC field: ACK slot, ACK delimiter, EOF (7); then the intermission (3), the part
// of the interframe space a back-to-back frame waits for.
constexpr int kTrailerBits = 1 + 1 + 7 + 3;

// Worst-case length of a stuffed stream of `bits` bits: alternating runs of four equal bits
// after a first bit of the same level as the run gain a stuff bit every four bits after the
// first (length.h, can_bitstuffing_len).
int stuffed(int bits, Stuffing stuffing) {
  if (stuffing == Stuffing::kNone || bits <= 0) return bits;
  return bits + (bits - 1) / 4;
}

void check_rate(double rate, const char* what) {
  if (!std::isfinite(rate) || !(rate > 0.0)) {
    throw std::invalid_argument(std::string(what) + " must be a finite number > 0 (got " +
                                std::to_string(rate) + ")");
  }
}

}  // namespace

FrameBits frame_bits(const CanBusFormat& format, int payload_bytes, Stuffing stuffing) {
  if (payload_bytes < 0 || payload_bytes > 64 ||
      !valid_payload_length(static_cast<std::uint8_t>(payload_bytes), format.fd)) {
    throw std::invalid_argument("frame_bits: " + std::to_string(payload_bytes) + " bytes is no " +
                                (format.fd
                                     ? "CAN FD payload length (0..8, 12, 16, 20, 24, 32, 48, 64)"
                                     : "classic CAN payload length (0..8)"));
  }
  const int data = 8 * payload_bytes;
  FrameBits bits;
  if (!format.fd) {
    bits.nominal =
        stuffed(kClassicHeaderBits + data + kClassicCrcFieldBits, stuffing) + kTrailerBits;
    return bits;
  }
  const int dynamic = stuffed(kFdArbitrationBits + kFdControlBits + data, stuffing);
  const int crc = payload_bytes <= 16 ? kFdCrc17Bits : kFdCrc21Bits;
  if (!format.brs) {
    bits.nominal = dynamic + crc + kCrcDelimiterBits + kTrailerBits;
    return bits;
  }
  // The stuff bits up to BRS (and the one right after it) go at the nominal rate.
  const int arbitration = stuffed(kFdArbitrationBits, stuffing);
  bits.nominal = arbitration + kCrcDelimiterBits + kTrailerBits;
  bits.data = dynamic - arbitration + crc;
  return bits;
}

double frame_time_s(const CanBusFormat& format, const FrameBits& bits) {
  check_rate(format.bitrate, "can bitrate");
  double t = static_cast<double>(bits.nominal) / format.bitrate;
  if (bits.data > 0) {
    check_rate(format.data_bitrate, "can data_bitrate");
    t += static_cast<double>(bits.data) / format.data_bitrate;
  }
  return t;
}

double bus_load(const CanBusFormat& format, std::span<const int> payloads_bytes, double rate_hz,
                Stuffing stuffing) {
  check_rate(rate_hz, "loop rate");
  double busy_s = 0.0;
  for (const int payload : payloads_bytes) {
    busy_s += frame_time_s(format, frame_bits(format, payload, stuffing));
  }
  return busy_s * rate_hz;
}

}  // namespace stagectl
