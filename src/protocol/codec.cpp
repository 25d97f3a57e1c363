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
  if (!std::isfinite(value) || !(value > 0.0)) {
    throw std::invalid_argument(std::string(name) + " must be finite and > 0, got " +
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
  if (position > kPosition48Max) position = kPosition48Max;
  if (position < kPosition48Min) position = kPosition48Min;
  // Two's complement: the low 48 bits of the 64-bit value are the 48-bit field.
  put_le(frame.data, static_cast<std::uint64_t>(position), 6);
  frame.data[6] = message.sequence;
  frame.data[7] = static_cast<std::uint8_t>(message.status & kEncoderStatusMask);
  return frame;
}

CanFrame encode_actuator(const ActuatorMessage& message, std::uint32_t node_id, bool fd) noexcept {
  CanFrame frame = make_frame(actuator_id(node_id), fd);
  put_le(frame.data, static_cast<std::uint32_t>(message.force_counts), 4);
  frame.data[4] = message.sequence;
  frame.data[5] = message.enable ? kActuatorControlEnable : std::uint8_t{0};
  // data[6], data[7] stay zero.
  return frame;
}

DecodeStatus decode_encoder(const CanFrame& frame, std::uint32_t node_id,
                            EncoderMessage& out) noexcept {
  const DecodeStatus envelope = check_envelope(frame, encoder_id(node_id));
  if (envelope != DecodeStatus::kOk) return envelope;
  if ((frame.data[7] & ~kEncoderStatusMask) != 0) return DecodeStatus::kReservedBits;
  std::uint64_t raw = get_le(frame.data, 6);
  // Sign-extend bit 47.
  if ((raw & (std::uint64_t{1} << 47)) != 0) raw |= ~((std::uint64_t{1} << 48) - 1);
  out.position_counts = static_cast<std::int64_t>(raw);
  out.sequence = frame.data[6];
  out.status = frame.data[7];
  return DecodeStatus::kOk;
}

DecodeStatus decode_actuator(const CanFrame& frame, std::uint32_t node_id,
                             ActuatorMessage& out) noexcept {
  const DecodeStatus envelope = check_envelope(frame, actuator_id(node_id));
  if (envelope != DecodeStatus::kOk) return envelope;
  if ((frame.data[5] & ~kActuatorControlMask) != 0 || frame.data[6] != 0 || frame.data[7] != 0) {
    return DecodeStatus::kReservedBits;
  }
  out.force_counts = static_cast<std::int32_t>(static_cast<std::uint32_t>(get_le(frame.data, 4)));
  out.sequence = frame.data[4];
  out.enable = (frame.data[5] & kActuatorControlEnable) != 0;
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
  // ±2^47 are exact doubles, so these comparisons are exact.
  if (x > static_cast<double>(kPosition48Max)) return {kPosition48Max, true};
  if (x < static_cast<double>(kPosition48Min)) return {kPosition48Min, true};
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

SequenceResult SequenceTracker::rt_observe(std::uint8_t sequence) noexcept {
  if (!has_last_) {
    has_last_ = true;
    last_ = sequence;
    last_gap_ = 0;
    return SequenceResult::kFirst;
  }
  const auto delta = static_cast<std::uint8_t>(sequence - last_);  // mod 256
  last_ = sequence;
  if (delta == 1) {
    last_gap_ = 0;
    return SequenceResult::kInOrder;
  }
  if (delta == 0) {
    last_gap_ = 0;
    return SequenceResult::kDuplicate;
  }
  last_gap_ = static_cast<std::uint8_t>(delta - 1);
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
  }
  return "unknown";
}

void FrameCounterSet::rt_count(FrameKind kind) noexcept {
  auto& c = counts_[static_cast<std::size_t>(kind)];
  // Single writer: a relaxed load + store is enough and avoids a locked RMW on the RT path.
  c.store(c.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
}

FrameCounters FrameCounterSet::snapshot() const noexcept {
  auto get = [this](FrameKind k) {
    return counts_[static_cast<std::size_t>(k)].load(std::memory_order_relaxed);
  };
  FrameCounters c;
  c.ok = get(FrameKind::kOk);
  c.wrong_length = get(FrameKind::kWrongLength);
  c.wrong_flags = get(FrameKind::kWrongFlags);
  c.reserved_bits = get(FrameKind::kReservedBits);
  c.sequence_jump = get(FrameKind::kSequenceJump);
  c.duplicate = get(FrameKind::kDuplicate);
  c.other_id = get(FrameKind::kOtherId);
  return c;
}

EncoderFrameClassifier::EncoderFrameClassifier(int node_id) : node_id_(checked_node_id(node_id)) {}

FrameKind EncoderFrameClassifier::rt_classify(const CanFrame& frame, EncoderMessage& out) noexcept {
  FrameKind kind = kind_of(decode_encoder(frame, node_id_, out));
  if (kind == FrameKind::kOk) {
    switch (tracker_.rt_observe(out.sequence)) {
      case SequenceResult::kFirst:
      case SequenceResult::kInOrder:
        break;
      case SequenceResult::kGap:
        kind = FrameKind::kSequenceJump;
        break;
      case SequenceResult::kDuplicate:
        kind = FrameKind::kDuplicate;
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
