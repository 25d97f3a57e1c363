#pragma once
// Pure encode/decode of the stagectl frame protocol (docs/protocol.md), unit conversions with
// saturation, and the receive-path classifier. No I/O, no clocks, no Linux headers.
//
// Thread contract: the free functions are pure and reentrant. A classifier or sequence
// tracker is owned by one thread (the one calling rt_*); its counters() may be read from any
// thread (relaxed atomics inside, single writer).

#include <atomic>
#include <cstddef>
#include <cstdint>

#include "stagectl/can/frame.hpp"
#include "stagectl/protocol/messages.hpp"

namespace stagectl {

// ---- Layout constants ---------------------------------------------------------------------

// Protocol version 2: 40-bit position, 16-bit sequence. Not compatible with v1 (48-bit
// position, 8-bit sequence); both ends must run the same version.
inline constexpr int kProtocolVersion = 2;
inline constexpr std::uint8_t kProtocolPayloadLength = 8;
// Node IDs 0..127 keep the encoder block 0x180..0x1FF and the actuator block 0x200..0x27F
// disjoint (the CANopen TPDO1/RPDO1 convention the IDs are borrowed from).
inline constexpr std::uint32_t kMaxNodeId = 127;
// The signed 40-bit position field: ±2^39 counts, ±54.9 m at the default 1e10 counts/m.
inline constexpr int kPositionBits = 40;
inline constexpr std::int64_t kPositionMin = -(std::int64_t{1} << (kPositionBits - 1));
inline constexpr std::int64_t kPositionMax = (std::int64_t{1} << (kPositionBits - 1)) - 1;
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
// (CANFD_BRS) or a classic frame. Positions outside the signed 40-bit range are saturated;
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
  std::int64_t counts = 0;  // within [kPositionMin, kPositionMax]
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
// Validate configured scale factors (finite and nonzero: negative reverses the direction) and
// the encoder's offset (finite); throw std::invalid_argument otherwise.
void check_counts_per_meter(double counts_per_meter);
void check_newton_per_count(double newton_per_count);
void check_position_offset(double offset_m);

// ---- Sequence tracking --------------------------------------------------------------------

// kBehind: the frame is older than the newest one seen (reordered or stale).
enum class SequenceResult : std::uint8_t { kFirst = 0, kInOrder, kGap, kDuplicate, kBehind };

// Follows a 16-bit wrapping sequence with the half-range rule: d = (seq − last) mod 65536 is
// 1 in order, 0 a duplicate, 2..32767 a forward jump (d − 1 frames lost; the tracker
// resynchronises on the new value, so one lost frame yields one kGap, not a stream of them),
// 32768..65535 a frame older than the newest (kBehind; the tracker keeps the newest). At 10 kHz
// half the range is 3.3 s, far beyond any reordering or stall the loop survives.
class SequenceTracker {
 public:
  static constexpr std::uint32_t kModulus = 65536;
  static constexpr std::uint32_t kHalfRange = kModulus / 2;

  SequenceResult rt_observe(std::uint16_t sequence) noexcept;
  // Frames skipped before the last observed one: d − 1 for kGap, 0 otherwise.
  std::uint16_t last_gap() const noexcept { return last_gap_; }
  // The newest sequence seen (a kBehind frame does not change it).
  std::uint16_t last_sequence() const noexcept { return last_; }
  bool has_last() const noexcept { return has_last_; }
  void reset() noexcept { has_last_ = false, last_gap_ = 0; }

 private:
  bool has_last_ = false;
  std::uint16_t last_ = 0;
  std::uint16_t last_gap_ = 0;
};

// ---- Receive-path classification ----------------------------------------------------------

enum class FrameKind : std::uint8_t {
  kOk = 0,
  kWrongLength,
  kWrongFlags,
  kReservedBits,
  kSequenceJump,  // decoded fine, frames were lost before it; the newest sample: use it
  kDuplicate,     // decoded fine, same sequence as the newest frame
  kOtherId,
  kBehind,  // decoded fine, but older than the newest frame (reordered or stale): ignore it
};
const char* to_string(FrameKind kind) noexcept;

// The frame counters, one line each (name, the FrameKind it counts), in FrameKind order: every
// classified frame is counted in exactly one of them, so total() is their sum. JSON writers
// list them with FrameCounters::visit under these names.
#define STAGECTL_FRAME_COUNTERS(X) \
  X(ok, kOk)                       \
  X(wrong_length, kWrongLength)    \
  X(wrong_flags, kWrongFlags)      \
  X(reserved_bits, kReservedBits)  \
  X(sequence_jump, kSequenceJump)  \
  X(duplicate, kDuplicate)         \
  X(other_id, kOtherId)            \
  X(behind, kBehind)

inline constexpr std::size_t kFrameKindCount = 8;

struct FrameCounters {
#define STAGECTL_X(name, kind) std::uint64_t name = 0;
  STAGECTL_FRAME_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // Not a frame count: the frames the forward jumps skipped (the sum of their gaps).
  std::uint64_t lost_frames = 0;

  std::uint64_t total() const noexcept {
    std::uint64_t sum = 0;
#define STAGECTL_X(name, kind) sum += name;
    STAGECTL_FRAME_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
    return sum;
  }
  // f(name, value) for every counter in the order above, then lost_frames.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(name, kind) f(#name, name);
    STAGECTL_FRAME_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
    f("lost_frames", lost_frames);
  }
};

// Counters shared by both classifiers: single writer, any reader.
class FrameCounterSet {
 public:
  void rt_count(FrameKind kind) noexcept;
  void rt_add_lost(std::uint64_t frames) noexcept;
  FrameCounters snapshot() const noexcept;

 private:
  std::atomic<std::uint64_t> counts_[kFrameKindCount] = {};
  std::atomic<std::uint64_t> lost_{0};
};

// Receive side of the controller: classifies each frame seen on the encoder ID. Every frame is
// counted in exactly one FrameCounters field. `out` is written for the frames that decode (kOk,
// kSequenceJump, kDuplicate, kBehind). The policy (docs/protocol.md): act on kOk and on
// kSequenceJump (the newest sample; last_gap() frames were lost and are counted in
// lost_frames); a kDuplicate is a repeat and a kBehind an old sample, neither is new data.
class EncoderFrameClassifier {
 public:
  explicit EncoderFrameClassifier(int node_id);  // throws std::invalid_argument
  FrameKind rt_classify(const CanFrame& frame, EncoderMessage& out) noexcept;
  FrameCounters counters() const noexcept { return counters_.snapshot(); }
  const SequenceTracker& sequence() const noexcept { return tracker_; }
  // Frames lost before the last classified frame: its gap for kSequenceJump, 0 otherwise.
  std::uint16_t last_gap() const noexcept { return last_gap_; }
  // E.g. after a restart of the drive or a safe-state clear: the next frame is kOk.
  void rt_reset_sequence() noexcept { tracker_.reset(); }
  std::uint32_t node_id() const noexcept { return node_id_; }

 private:
  std::uint32_t node_id_;
  SequenceTracker tracker_;
  std::uint16_t last_gap_ = 0;
  FrameCounterSet counters_;
};

// Receive side of the drive/emulator: classifies frames on the actuator ID. The actuator
// sequence echoes an encoder sequence, so it is not tracked here (lockstep matching is the
// emulator's job); kSequenceJump, kDuplicate and kBehind never occur.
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
