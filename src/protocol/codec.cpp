#include "stagectl/protocol/codec.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace stagectl {

namespace {

// Little-endian field access on the payload; explicit shifts so the result does not depend on
// the host byte order.
void put_le(std::uint8_t* p, std::uint64_t value, int bytes) noexcept {
  for (int i = 0; i < bytes; ++i) {
    p[i] = static_cast<std::uint8_t>(value >> (8 * i));
  }
}

std::uint64_t get_le(const std::uint8_t* p, int bytes) noexcept {
  std::uint64_t value = 0;
  for (int i = 0; i < bytes; ++i) {
    value |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  }
  return value;
}

CanFrame make_frame(std::uint32_t id, bool fd) noexcept {
  CanFrame frame;
  frame.id = id;
  frame.length = kProtocolPayloadLength;
  frame.fd = fd;
  frame.bit_rate_switch = fd;
  return frame;
}

// The checks common to both messages, in the documented order.
DecodeStatus check_envelope(const CanFrame& frame, std::uint32_t expected_id) noexcept {
  if (frame.error) return DecodeStatus::kWrongFlags;
  if (frame.id != expected_id) return DecodeStatus::kWrongId;
  if (frame.extended || frame.remote) return DecodeStatus::kWrongFlags;
  if (frame.length != kProtocolPayloadLength) return DecodeStatus::kWrongLength;
  return DecodeStatus::kOk;
}

// One counter per FrameKind, in enum order (the table's last kind is the enum's last).
#define STAGECTL_X(name, kind) +1
static_assert(0 STAGECTL_FRAME_COUNTERS(STAGECTL_X) == kFrameKindCount);
#undef STAGECTL_X
static_assert(static_cast<std::size_t>(FrameKind::kBehind) + 1 == kFrameKindCount);

FrameKind kind_of(DecodeStatus status) noexcept {
  switch (status) {
    case DecodeStatus::kOk:
      return FrameKind::kOk;
    case DecodeStatus::kWrongId:
      return FrameKind::kOtherId;
    case DecodeStatus::kWrongLength:
      return FrameKind::kWrongLength;
    case DecodeStatus::kWrongFlags:
      return FrameKind::kWrongFlags;
    case DecodeStatus::kReservedBits:
      return FrameKind::kReservedBits;
  }
  return FrameKind::kOtherId;
}

void check_scale(double value, const char* name) {
  if (!std::isfinite(value) || value == 0.0) {
    throw std::invalid_argument(std::string(name) + " must be finite and nonzero, got " +
                                std::to_string(value));
  }
}

}  // namespace

std::uint32_t checked_node_id(int node_id) {
  if (node_id < 0 || node_id > static_cast<int>(kMaxNodeId)) {
    throw std::invalid_argument(
        "can.node_id must be in 0..127 (encoder ID 0x180+node, actuator "
        "ID 0x200+node must not overlap), got " +
        std::to_string(node_id));
  }
  return static_cast<std::uint32_t>(node_id);
}

CanFrame encode_encoder(const EncoderMessage& message, std::uint32_t node_id, bool fd) noexcept {
  CanFrame frame = make_frame(encoder_id(node_id), fd);
  std::int64_t position = message.position_counts;
  if (position > kPositionMax) position = kPositionMax;
  if (position < kPositionMin) position = kPositionMin;
  // Two's complement: the low 40 bits of the 64-bit value are the 40-bit field.
  put_le(frame.data, static_cast<std::uint64_t>(position), 5);
  put_le(frame.data + 5, message.sequence, 2);
  frame.data[7] = static_cast<std::uint8_t>(message.status & kEncoderStatusMask);
  return frame;
}

CanFrame encode_actuator(const ActuatorMessage& message, std::uint32_t node_id, bool fd) noexcept {
  CanFrame frame = make_frame(actuator_id(node_id), fd);
  put_le(frame.data, static_cast<std::uint32_t>(message.force_counts), 4);
  put_le(frame.data + 4, message.sequence, 2);
  frame.data[6] = message.enable ? kActuatorControlEnable : std::uint8_t{0};
  // data[7] stays zero.
  return frame;
}

DecodeStatus decode_encoder(const CanFrame& frame, std::uint32_t node_id,
                            EncoderMessage& out) noexcept {
  const DecodeStatus envelope = check_envelope(frame, encoder_id(node_id));
  if (envelope != DecodeStatus::kOk) return envelope;
  if ((frame.data[7] & ~kEncoderStatusMask) != 0) return DecodeStatus::kReservedBits;
  std::uint64_t raw = get_le(frame.data, 5);
  // Sign-extend bit 39.
  constexpr std::uint64_t kSignBit = std::uint64_t{1} << (kPositionBits - 1);
  if ((raw & kSignBit) != 0) raw |= ~((std::uint64_t{1} << kPositionBits) - 1);
  out.position_counts = static_cast<std::int64_t>(raw);
  out.sequence = static_cast<std::uint16_t>(get_le(frame.data + 5, 2));
  out.status = frame.data[7];
  return DecodeStatus::kOk;
}

DecodeStatus decode_actuator(const CanFrame& frame, std::uint32_t node_id,
                             ActuatorMessage& out) noexcept {
  const DecodeStatus envelope = check_envelope(frame, actuator_id(node_id));
  if (envelope != DecodeStatus::kOk) return envelope;
  if ((frame.data[6] & ~kActuatorControlMask) != 0 || frame.data[7] != 0) {
    return DecodeStatus::kReservedBits;
  }
  out.force_counts = static_cast<std::int32_t>(static_cast<std::uint32_t>(get_le(frame.data, 4)));
  out.sequence = static_cast<std::uint16_t>(get_le(frame.data + 4, 2));
  out.enable = (frame.data[6] & kActuatorControlEnable) != 0;
  return DecodeStatus::kOk;
}

const char* to_string(DecodeStatus status) noexcept {
  switch (status) {
    case DecodeStatus::kOk:
      return "ok";
    case DecodeStatus::kWrongId:
      return "wrong id";
    case DecodeStatus::kWrongLength:
      return "wrong length";
    case DecodeStatus::kWrongFlags:
      return "wrong flags";
    case DecodeStatus::kReservedBits:
      return "reserved bits set";
  }
  return "unknown";
}

PositionCounts meters_to_counts(double meters, double counts_per_meter) noexcept {
  const double x = std::round(meters * counts_per_meter);
  if (std::isnan(x)) return {0, true};
  // ±2^39 and 2^39 − 1 are exact doubles, so these comparisons are exact.
  if (x > static_cast<double>(kPositionMax)) return {kPositionMax, true};
  if (x < static_cast<double>(kPositionMin)) return {kPositionMin, true};
  return {static_cast<std::int64_t>(x), false};
}

double counts_to_meters(std::int64_t counts, double counts_per_meter) noexcept {
  return static_cast<double>(counts) / counts_per_meter;
}

ForceCounts newtons_to_counts(double newtons, double newton_per_count) noexcept {
  const double x = std::round(newtons / newton_per_count);
  if (std::isnan(x)) return {0, true};
  constexpr double kMax = 2147483647.0;
  constexpr double kMin = -2147483648.0;
  if (x > kMax) return {INT32_MAX, true};
  if (x < kMin) return {INT32_MIN, true};
  return {static_cast<std::int32_t>(x), false};
}

double counts_to_newtons(std::int32_t counts, double newton_per_count) noexcept {
  return static_cast<double>(counts) * newton_per_count;
}

void check_counts_per_meter(double counts_per_meter) {
  check_scale(counts_per_meter, "encoder.counts_per_meter");
}

void check_newton_per_count(double newton_per_count) {
  check_scale(newton_per_count, "actuator.newton_per_count");
}

void check_position_offset(double offset_m) {
  if (!std::isfinite(offset_m)) {
    throw std::invalid_argument("encoder.offset_m must be finite, got " + std::to_string(offset_m));
  }
}

SequenceResult SequenceTracker::rt_observe(std::uint16_t sequence) noexcept {
  if (!has_last_) {
    has_last_ = true;
    last_ = sequence;
    last_gap_ = 0;
    return SequenceResult::kFirst;
  }
  const auto delta = static_cast<std::uint16_t>(sequence - last_);  // mod 65536
  last_gap_ = 0;
  if (delta == 1) {
    last_ = sequence;
    return SequenceResult::kInOrder;
  }
  if (delta == 0) return SequenceResult::kDuplicate;
  if (delta >= kHalfRange) return SequenceResult::kBehind;  // keep the newest
  last_ = sequence;
  last_gap_ = static_cast<std::uint16_t>(delta - 1);
  return SequenceResult::kGap;
}

const char* to_string(FrameKind kind) noexcept {
  switch (kind) {
    case FrameKind::kOk:
      return "ok";
    case FrameKind::kWrongLength:
      return "wrong length";
    case FrameKind::kWrongFlags:
      return "wrong flags";
    case FrameKind::kReservedBits:
      return "reserved bits";
    case FrameKind::kSequenceJump:
      return "sequence jump";
    case FrameKind::kDuplicate:
      return "duplicate";
    case FrameKind::kOtherId:
      return "other id";
    case FrameKind::kBehind:
      return "behind";
  }
  return "unknown";
}

void FrameCounterSet::rt_count(FrameKind kind) noexcept {
  auto& c = counts_[static_cast<std::size_t>(kind)];
  // Single writer: a relaxed load + store is enough and avoids a locked RMW on the RT path.
  c.store(c.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
}

void FrameCounterSet::rt_add_lost(std::uint64_t frames) noexcept {
  lost_.store(lost_.load(std::memory_order_relaxed) + frames, std::memory_order_relaxed);
}

FrameCounters FrameCounterSet::snapshot() const noexcept {
  auto get = [this](FrameKind k) {
    return counts_[static_cast<std::size_t>(k)].load(std::memory_order_relaxed);
  };
  FrameCounters c;
#define STAGECTL_X(name, kind) c.name = get(FrameKind::kind);
  STAGECTL_FRAME_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  c.lost_frames = lost_.load(std::memory_order_relaxed);
  return c;
}

EncoderFrameClassifier::EncoderFrameClassifier(int node_id) : node_id_(checked_node_id(node_id)) {}

FrameKind EncoderFrameClassifier::rt_classify(const CanFrame& frame, EncoderMessage& out) noexcept {
  FrameKind kind = kind_of(decode_encoder(frame, node_id_, out));
  last_gap_ = 0;
  if (kind == FrameKind::kOk) {
    switch (tracker_.rt_observe(out.sequence)) {
      case SequenceResult::kFirst:
      case SequenceResult::kInOrder:
        break;
      case SequenceResult::kGap:
        kind = FrameKind::kSequenceJump;
        last_gap_ = tracker_.last_gap();
        counters_.rt_add_lost(last_gap_);
        break;
      case SequenceResult::kDuplicate:
        kind = FrameKind::kDuplicate;
        break;
      case SequenceResult::kBehind:
        kind = FrameKind::kBehind;
        break;
    }
  }
  counters_.rt_count(kind);
  return kind;
}

ActuatorFrameClassifier::ActuatorFrameClassifier(int node_id)
    : node_id_(checked_node_id(node_id)) {}

FrameKind ActuatorFrameClassifier::drive_classify(const CanFrame& frame,
                                                  ActuatorMessage& out) noexcept {
  const FrameKind kind = kind_of(decode_actuator(frame, node_id_, out));
  counters_.rt_count(kind);
  return kind;
}

}  // namespace stagectl
