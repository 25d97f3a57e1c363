#pragma once
// Pure encode/decode of the stagectl frame protocol (docs/protocol.md), unit conversions with
// saturation, and the receive-path classifier. No I/O, no clocks, no Linux headers.
//
// Thread contract: the free functions are pure and reentrant. A classifier or sequence
// tracker is owned by one thread (the one calling rt_*); its counters() may be read from any
// thread (relaxed atomics inside, single writer).

#include <atomic>
#include <cstdint>

#include "stagectl/can/frame.hpp"
#include "stagectl/protocol/messages.hpp"

namespace stagectl {

// ---- Layout constants ---------------------------------------------------------------------

inline constexpr std::uint8_t kProtocolPayloadLength = 8;
// Node IDs 0..127 keep the encoder block 0x180..0x1FF and the actuator block 0x200..0x27F
// disjoint (the CANopen TPDO1/RPDO1 convention the IDs are borrowed from).
inline constexpr std::uint32_t kMaxNodeId = 127;
inline constexpr std::int64_t kPosition48Min = -(std::int64_t{1} << 47);
inline constexpr std::int64_t kPosition48Max = (std::int64_t{1} << 47) - 1;
inline constexpr std::uint8_t kEncoderStatusMask =
    EncoderStatus::kEncoderFault | EncoderStatus::kDriveFault | EncoderStatus::kDriveEnabled;
inline constexpr std::uint8_t kActuatorControlEnable = 1u << 0;
inline constexpr std::uint8_t kActuatorControlMask = kActuatorControlEnable;

constexpr std::uint32_t encoder_id(std::uint32_t node_id) noexcept {
  return kEncoderBaseId + node_id;
}
constexpr std::uint32_t actuator_id(std::uint32_t node_id) noexcept {
  return kActuatorBaseId + node_id;
}
// Validates a configured node ID (0..127); throws std::invalid_argument otherwise.
std::uint32_t checked_node_id(int node_id);

// ---- Encoding -----------------------------------------------------------------------------
// Both encoders produce an 8-byte data frame; fd selects a CAN FD frame with bit-rate switching
// (CANFD_BRS) or a classic frame. Positions outside the signed 48-bit range are saturated;
// status/control bits outside the defined ones are cleared (a corrupt frame for fault injection
// is made by editing the returned bytes).

CanFrame encode_encoder(const EncoderMessage& message, std::uint32_t node_id, bool fd) noexcept;
CanFrame encode_actuator(const ActuatorMessage& message, std::uint32_t node_id, bool fd) noexcept;

// ---- Decoding -----------------------------------------------------------------------------
// Checks in this order: error frame → kWrongFlags; identifier ≠ expected → kWrongId;
// extended or remote → kWrongFlags; length ≠ 8 → kWrongLength; undefined bits set →
// kReservedBits. Both classic and FD frames are accepted. `out` is written only on kOk.

DecodeStatus decode_encoder(const CanFrame& frame, std::uint32_t node_id,
                            EncoderMessage& out) noexcept;
DecodeStatus decode_actuator(const CanFrame& frame, std::uint32_t node_id,
                             ActuatorMessage& out) noexcept;
const char* to_string(DecodeStatus status) noexcept;

// ---- Unit conversions ---------------------------------------------------------------------
// Round half away from zero (std::round, independent of the FP rounding mode, so that
// `stagectl sim` and the frames quantise identically), saturating to the field's range.
// NaN gives 0 with saturated = true (not representable).

struct PositionCounts {
  std::int64_t counts = 0;  // within [kPosition48Min, kPosition48Max]
  bool saturated = false;
};
struct ForceCounts {
  std::int32_t counts = 0;
  bool saturated = false;
};

PositionCounts meters_to_counts(double meters, double counts_per_meter) noexcept;
double counts_to_meters(std::int64_t counts, double counts_per_meter) noexcept;
ForceCounts newtons_to_counts(double newtons, double newton_per_count) noexcept;
double counts_to_newtons(std::int32_t counts, double newton_per_count) noexcept;
// Validate configured scale factors (finite, > 0); throw std::invalid_argument otherwise.
void check_counts_per_meter(double counts_per_meter);
void check_newton_per_count(double newton_per_count);

// ---- Sequence tracking --------------------------------------------------------------------

enum class SequenceResult : std::uint8_t { kFirst = 0, kInOrder, kGap, kDuplicate };

// Follows an 8-bit wrapping sequence. After a gap it resynchronises on the new value, so one
// lost frame yields one kGap, not a stream of them.
class SequenceTracker {
 public:
  SequenceResult rt_observe(std::uint8_t sequence) noexcept;
  // Frames skipped before the last observed one: (seq − previous − 1) mod 256; 0 unless kGap.
  std::uint8_t last_gap() const noexcept { return last_gap_; }
  std::uint8_t last_sequence() const noexcept { return last_; }
  bool has_last() const noexcept { return has_last_; }
  void reset() noexcept { has_last_ = false, last_gap_ = 0; }

 private:
  bool has_last_ = false;
  std::uint8_t last_ = 0;
  std::uint8_t last_gap_ = 0;
};

// ---- Receive-path classification ----------------------------------------------------------

enum class FrameKind : std::uint8_t {
  kOk = 0,
  kWrongLength,
  kWrongFlags,
  kReservedBits,
  kSequenceJump,  // decoded fine, but frames were lost (or reordered) before it
  kDuplicate,     // decoded fine, same sequence as the previous frame
  kOtherId,
};
const char* to_string(FrameKind kind) noexcept;

struct FrameCounters {
  std::uint64_t ok = 0;
  std::uint64_t wrong_length = 0;
  std::uint64_t wrong_flags = 0;
  std::uint64_t reserved_bits = 0;
  std::uint64_t sequence_jump = 0;
  std::uint64_t duplicate = 0;
  std::uint64_t other_id = 0;
  std::uint64_t total() const noexcept {
    return ok + wrong_length + wrong_flags + reserved_bits + sequence_jump + duplicate + other_id;
  }
};

// Counters shared by both classifiers: single writer, any reader.
class FrameCounterSet {
 public:
  void rt_count(FrameKind kind) noexcept;
  FrameCounters snapshot() const noexcept;

 private:
  std::atomic<std::uint64_t> counts_[7] = {};
};

// Receive side of the controller: classifies each frame seen on the encoder ID. Every frame is
// counted in exactly one FrameCounters field. `out` is written for kOk, kSequenceJump and
// kDuplicate (the frame's content is valid); whether to act on a jump or a duplicate is the
// caller's policy (only kOk frames are acted on).
class EncoderFrameClassifier {
 public:
  explicit EncoderFrameClassifier(int node_id);  // throws std::invalid_argument
  FrameKind rt_classify(const CanFrame& frame, EncoderMessage& out) noexcept;
  FrameCounters counters() const noexcept { return counters_.snapshot(); }
  const SequenceTracker& sequence() const noexcept { return tracker_; }
  // E.g. after a restart of the drive or a safe-state clear: the next frame is kOk.
  void rt_reset_sequence() noexcept { tracker_.reset(); }
  std::uint32_t node_id() const noexcept { return node_id_; }

 private:
  std::uint32_t node_id_;
  SequenceTracker tracker_;
  FrameCounterSet counters_;
};

// Receive side of the drive/emulator: classifies frames on the actuator ID. The actuator
// sequence echoes an encoder sequence, so it is not tracked here (lockstep matching is the
// emulator's job); kSequenceJump and kDuplicate never occur.
class ActuatorFrameClassifier {
 public:
  explicit ActuatorFrameClassifier(int node_id);  // throws std::invalid_argument
  FrameKind drive_classify(const CanFrame& frame, ActuatorMessage& out) noexcept;
  FrameCounters counters() const noexcept { return counters_.snapshot(); }
  std::uint32_t node_id() const noexcept { return node_id_; }

 private:
  std::uint32_t node_id_;
  FrameCounterSet counters_;
};

}  // namespace stagectl
