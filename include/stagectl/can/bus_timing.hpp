#pragma once
// Bit times of CAN and CAN FD frames on the wire, and the share of a loop cycle they occupy on
// a bus. Pure: no I/O. Field by field in docs/bus.md.
//
// The frame lengths follow the Linux kernel's include/linux/can/length.h (can_frame_bits()
// with the intermission, 11-bit identifiers):
//   classic: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4 (the header, 19), data 8·n,
//            CRC 15, CRC delimiter 1; then ACK slot 1, ACK delimiter 1, EOF 7, intermission 3.
//            Worst-case stuffing over the header, data and CRC field (L bits: L + (L−1)/4).
//   CAN FD:  SOF 1, identifier 11, RRS 1, IDE 1, FDF 1, res 1, BRS 1, ESI 1, DLC 4 (the
//            header, 22), data 8·n; worst-case dynamic stuffing over these; then the CRC field:
//            stuff count 4, CRC 17 (n ≤ 16) or 21, CRC delimiter 1 and the fixed stuff bits,
//            6 or 7 (always there); then ACK slot 1, ACK delimiter 1, EOF 7, intermission 3.
// With the bit-rate switch the bits after BRS up to the last CRC bit go at the data rate: the
// switch happens at the sample points of the BRS bit and of the CRC delimiter, so both count at
// the nominal rate (an upper bound), and so do the stuff bits of the header up to BRS,
// (17 − 1)/4 = 4 in the worst case. Without BRS, and for classic frames, all bits are nominal.

#include <span>

namespace stagectl {

// How one bus carries frames.
struct CanBusFormat {
  bool fd = true;               // CAN FD frames; false: classic CAN 2.0
  bool brs = true;              // CAN FD: the data phase at data_bitrate
  double bitrate = 1.0e6;       // nominal (arbitration) bit rate [bit/s]
  double data_bitrate = 8.0e6;  // CAN FD data phase [bit/s]; unused without fd and brs
};

// The bits of one frame, by the rate they go at.
struct FrameBits {
  int nominal = 0;  // at the nominal bit rate
  int data = 0;     // at the data bit rate (CAN FD with BRS; 0 otherwise)
  int total() const noexcept { return nominal + data; }
};

enum class Stuffing {
  kNone,       // no dynamic stuff bits (CAN FD's fixed stuff bits are always counted)
  kWorstCase,  // one stuff bit after the first five bits, then after every four
};

// One frame with an 11-bit identifier and `payload_bytes` of data, intermission included.
// Throws std::invalid_argument for a length the format cannot carry (0..8 classic; 0..8, 12,
// 16, 20, 24, 32, 48, 64 CAN FD).
FrameBits frame_bits(const CanBusFormat& format, int payload_bytes, Stuffing stuffing);

// nominal / bitrate + data / data_bitrate [s]. Throws std::invalid_argument for a rate that
// is not finite and > 0 (data_bitrate only when the frame has data-phase bits).
double frame_time_s(const CanBusFormat& format, const FrameBits& bits);

// The share of each loop period (1 / rate_hz) that one frame of each payload length occupies:
// rate_hz · Σ frame_time_s. Above 1 the bus cannot carry them. Throws std::invalid_argument for
// a rate_hz that is not finite and > 0, and as frame_bits and frame_time_s.
double bus_load(const CanBusFormat& format, std::span<const int> payloads_bytes, double rate_hz,
                Stuffing stuffing);

}  // namespace stagectl
