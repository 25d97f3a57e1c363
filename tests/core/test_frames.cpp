// Golden-byte and behaviour tests of the frame protocol v2 (docs/protocol.md). The expected
// bytes are written out by hand from the protocol definition (little-endian, two's
// complement; the rows of the docs' golden-bytes table), not produced by the encoder.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "stagectl/can/frame.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/protocol/scaling.hpp"

namespace stagectl {
namespace {

std::vector<std::uint8_t> payload(const CanFrame& f) {
  return std::vector<std::uint8_t>(f.data, f.data + f.length);
}

CanFrame frame_with(std::uint32_t id, std::initializer_list<std::uint8_t> bytes, bool fd = true) {
  CanFrame f;
  f.id = id;
  f.fd = fd;
  f.bit_rate_switch = fd;
  f.length = static_cast<std::uint8_t>(bytes.size());
  std::size_t i = 0;
  for (auto b : bytes) f.data[i++] = b;
  return f;
}

using Bytes = std::vector<std::uint8_t>;

// ---- Encoder message: golden bytes -------------------------------------------------------

TEST(EncoderFrame, MinusOneCountIsAllOnes) {
  const CanFrame f = encode_encoder({-1, 0x00, 0x00}, 1, true);
  EXPECT_EQ(f.id, 0x181u);
  EXPECT_EQ(f.length, 8);
  EXPECT_TRUE(f.fd);
  EXPECT_TRUE(f.bit_rate_switch);
  EXPECT_FALSE(f.extended || f.remote || f.error);
  EXPECT_EQ(payload(f), (Bytes{0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x00}));
}

TEST(EncoderFrame, GoldenBytes) {
  struct Case {
    std::int64_t position;
    std::uint16_t sequence;
    std::uint8_t status;
    Bytes bytes;
  };
  // Bytes 0–4 position (40-bit), 5–6 sequence (uint16 LE), 7 status.
  const std::vector<Case> cases = {
      {-1, 0x0000, 0x00, {0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x00}},
      {0x123456789A, 0x0000, 0x00, {0x9a, 0x78, 0x56, 0x34, 0x12, 0x00, 0x00, 0x00}},
      {-0x123456789A, 0x1234, 0x02, {0x66, 0x87, 0xa9, 0xcb, 0xed, 0x34, 0x12, 0x02}},
      {(std::int64_t{1} << 39) - 1, 0, 0, {0xff, 0xff, 0xff, 0xff, 0x7f, 0, 0, 0}},
      {-(std::int64_t{1} << 39), 0, 0, {0x00, 0x00, 0x00, 0x00, 0x80, 0, 0, 0}},
      {0, 0xabcd, 0x05, {0x00, 0x00, 0x00, 0x00, 0x00, 0xcd, 0xab, 0x05}},
      {1, 0xffff, 0x07, {0x01, 0x00, 0x00, 0x00, 0x00, 0xff, 0xff, 0x07}},
      {-2, 0x0100, 0x04, {0xfe, 0xff, 0xff, 0xff, 0xff, 0x00, 0x01, 0x04}},
  };
  for (const auto& c : cases) {
    const CanFrame f = encode_encoder({c.position, c.sequence, c.status}, 5, false);
    EXPECT_EQ(f.id, 0x185u);
    EXPECT_FALSE(f.fd);
    EXPECT_FALSE(f.bit_rate_switch);
    EXPECT_EQ(payload(f), c.bytes) << "position " << c.position;

    EncoderMessage m;
    ASSERT_EQ(decode_encoder(frame_with(0x185, {c.bytes[0], c.bytes[1], c.bytes[2], c.bytes[3],
                                                c.bytes[4], c.bytes[5], c.bytes[6], c.bytes[7]}),
                             5, m),
              DecodeStatus::kOk);
    EXPECT_EQ(m.position_counts, c.position);
    EXPECT_EQ(m.sequence, c.sequence);
    EXPECT_EQ(m.status, c.status);
  }
}

TEST(EncoderFrame, OutOfRangePositionSaturatesAndUndefinedStatusBitsAreCleared) {
  const CanFrame hi = encode_encoder({std::int64_t{1} << 40, 0, 0xff}, 1, true);
  EXPECT_EQ(payload(hi), (Bytes{0xff, 0xff, 0xff, 0xff, 0x7f, 0x00, 0x00, 0x07}));
  const CanFrame lo = encode_encoder({std::numeric_limits<std::int64_t>::min(), 0, 0}, 1, true);
  EXPECT_EQ(payload(lo), (Bytes{0x00, 0x00, 0x00, 0x00, 0x80, 0x00, 0x00, 0x00}));
  // One beyond each end saturates too (a v1 48-bit value does not wrap into the field).
  EXPECT_EQ(payload(encode_encoder({std::int64_t{1} << 39, 0, 0}, 1, true)),
            (Bytes{0xff, 0xff, 0xff, 0xff, 0x7f, 0x00, 0x00, 0x00}));
  EXPECT_EQ(payload(encode_encoder({-(std::int64_t{1} << 39) - 1, 0, 0}, 1, true)),
            (Bytes{0x00, 0x00, 0x00, 0x00, 0x80, 0x00, 0x00, 0x00}));
}

TEST(EncoderFrame, DecodeSignExtendsBit39) {
  EncoderMessage m;
  ASSERT_EQ(decode_encoder(frame_with(0x181, {0, 0, 0, 0, 0x80, 0, 0, 0}), 1, m),
            DecodeStatus::kOk);
  EXPECT_EQ(m.position_counts, -(std::int64_t{1} << 39));
  EXPECT_EQ(m.position_counts, kPositionMin);
  ASSERT_EQ(decode_encoder(frame_with(0x181, {0xff, 0xff, 0xff, 0xff, 0x7f, 0, 0, 0}), 1, m),
            DecodeStatus::kOk);
  EXPECT_EQ(m.position_counts, (std::int64_t{1} << 39) - 1);
  EXPECT_EQ(m.position_counts, kPositionMax);
  // The sequence bytes do not leak into the position.
  ASSERT_EQ(decode_encoder(frame_with(0x181, {0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0}), 1, m),
            DecodeStatus::kOk);
  EXPECT_EQ(m.position_counts, -1);
  EXPECT_EQ(m.sequence, 0xffff);
}

// ---- Actuator message: golden bytes ------------------------------------------------------

TEST(ActuatorFrame, GoldenBytes) {
  struct Case {
    std::int32_t force;
    std::uint16_t sequence;
    bool enable;
    Bytes bytes;
  };
  // Bytes 0–3 force, 4–5 sequence echo (uint16 LE), 6 control, 7 zero.
  const std::vector<Case> cases = {
      {0x12345678, 0xbeef, true, {0x78, 0x56, 0x34, 0x12, 0xef, 0xbe, 0x01, 0x00}},
      {-1, 0x0000, true, {0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x01, 0x00}},
      {-2, 0xffff, false, {0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00}},
      {0, 0x0000, false, {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00}},
      {std::numeric_limits<std::int32_t>::max(), 1, true, {0xff, 0xff, 0xff, 0x7f, 1, 0, 1, 0}},
      {std::numeric_limits<std::int32_t>::min(),
       0x0102,
       true,
       {0x00, 0x00, 0x00, 0x80, 2, 1, 1, 0}},
  };
  for (const auto& c : cases) {
    const CanFrame f = encode_actuator({c.force, c.sequence, c.enable}, 127, true);
    EXPECT_EQ(f.id, 0x27fu);
    EXPECT_EQ(f.length, 8);
    EXPECT_TRUE(f.fd && f.bit_rate_switch);
    EXPECT_EQ(payload(f), c.bytes) << "force " << c.force;

    CanFrame g;
    g.id = 0x27f;
    g.length = 8;
    for (int i = 0; i < 8; ++i) g.data[i] = c.bytes[static_cast<std::size_t>(i)];
    ActuatorMessage m;
    ASSERT_EQ(decode_actuator(g, 127, m), DecodeStatus::kOk);
    EXPECT_EQ(m.force_counts, c.force);
    EXPECT_EQ(m.sequence, c.sequence);
    EXPECT_EQ(m.enable, c.enable);
  }
}

// ---- Every decode error kind, both messages ------------------------------------------------

TEST(Decode, ErrorKinds) {
  const CanFrame good_enc = encode_encoder({42, 7, EncoderStatus::kDriveEnabled}, 1, true);
  const CanFrame good_act = encode_actuator({42, 7, true}, 1, true);
  EncoderMessage em;
  ActuatorMessage am;
  ASSERT_EQ(decode_encoder(good_enc, 1, em), DecodeStatus::kOk);
  ASSERT_EQ(decode_actuator(good_act, 1, am), DecodeStatus::kOk);

  // Wrong id: another node, and the other message type.
  EXPECT_EQ(decode_encoder(good_enc, 2, em), DecodeStatus::kWrongId);
  EXPECT_EQ(decode_encoder(good_act, 1, em), DecodeStatus::kWrongId);
  EXPECT_EQ(decode_actuator(good_enc, 1, am), DecodeStatus::kWrongId);

  for (int len_i : {0, 1, 7, 12, 64}) {
    const auto len = static_cast<std::uint8_t>(len_i);
    CanFrame e = good_enc, a = good_act;
    e.length = len;
    a.length = len;
    EXPECT_EQ(decode_encoder(e, 1, em), DecodeStatus::kWrongLength) << int{len};
    EXPECT_EQ(decode_actuator(a, 1, am), DecodeStatus::kWrongLength) << int{len};
  }

  for (int flag = 0; flag < 3; ++flag) {
    CanFrame e = good_enc, a = good_act;
    for (CanFrame* f : {&e, &a}) {
      if (flag == 0) f->extended = true;
      if (flag == 1) f->remote = true;
      if (flag == 2) f->error = true;
    }
    EXPECT_EQ(decode_encoder(e, 1, em), DecodeStatus::kWrongFlags) << flag;
    EXPECT_EQ(decode_actuator(a, 1, am), DecodeStatus::kWrongFlags) << flag;
  }

  for (int bit = 3; bit < 8; ++bit) {
    CanFrame e = good_enc;
    e.data[7] = static_cast<std::uint8_t>(e.data[7] | (1u << bit));
    EXPECT_EQ(decode_encoder(e, 1, em), DecodeStatus::kReservedBits) << bit;
  }
  for (int bit = 1; bit < 8; ++bit) {
    CanFrame a = good_act;
    a.data[6] = static_cast<std::uint8_t>(a.data[6] | (1u << bit));
    EXPECT_EQ(decode_actuator(a, 1, am), DecodeStatus::kReservedBits) << bit;
  }
  for (int bit = 0; bit < 8; ++bit) {
    CanFrame a = good_act;
    a.data[7] = static_cast<std::uint8_t>(1u << bit);
    EXPECT_EQ(decode_actuator(a, 1, am), DecodeStatus::kReservedBits) << bit;
  }
  // Every value of the sequence bytes is valid.
  {
    CanFrame a = good_act;
    a.data[4] = 0xff;
    a.data[5] = 0xff;
    ASSERT_EQ(decode_actuator(a, 1, am), DecodeStatus::kOk);
    EXPECT_EQ(am.sequence, 0xffff);
  }

  // A failed decode leaves the output untouched.
  EncoderMessage sentinel{-77, 3, 1};
  CanFrame bad = good_enc;
  bad.length = 7;
  decode_encoder(bad, 1, sentinel);
  EXPECT_EQ(sentinel.position_counts, -77);

  // Classic and FD frames decode alike; bytes beyond 8 in an FD buffer are ignored only if the
  // length says 8.
  CanFrame classic = encode_encoder({42, 7, EncoderStatus::kDriveEnabled}, 1, false);
  classic.data[20] = 0xee;
  ASSERT_EQ(decode_encoder(classic, 1, em), DecodeStatus::kOk);
  EXPECT_EQ(em.position_counts, 42);
}

TEST(Decode, RandomRoundTrip) {
  std::mt19937_64 rng(12345);
  std::uniform_int_distribution<std::int64_t> pos(kPositionMin, kPositionMax);
  std::uniform_int_distribution<std::int32_t> force(std::numeric_limits<std::int32_t>::min(),
                                                    std::numeric_limits<std::int32_t>::max());
  std::uniform_int_distribution<int> byte(0, 255);
  std::uniform_int_distribution<int> word(0, 65535);
  for (int i = 0; i < 20000; ++i) {
    const EncoderMessage e{pos(rng), static_cast<std::uint16_t>(word(rng)),
                           static_cast<std::uint8_t>(byte(rng) & kEncoderStatusMask)};
    EncoderMessage e2;
    ASSERT_EQ(decode_encoder(encode_encoder(e, 3, (i & 1) != 0), 3, e2), DecodeStatus::kOk);
    ASSERT_EQ(e2.position_counts, e.position_counts);
    ASSERT_EQ(e2.sequence, e.sequence);
    ASSERT_EQ(e2.status, e.status);
    const ActuatorMessage a{force(rng), static_cast<std::uint16_t>(word(rng)), (i & 2) != 0};
    ActuatorMessage a2;
    ASSERT_EQ(decode_actuator(encode_actuator(a, 3, (i & 1) != 0), 3, a2), DecodeStatus::kOk);
    ASSERT_EQ(a2.force_counts, a.force_counts);
    ASSERT_EQ(a2.sequence, a.sequence);
    ASSERT_EQ(a2.enable, a.enable);
  }
}

TEST(PayloadLength, DlcCodes) {
  for (int n = 0; n <= 64; ++n) {
    const auto len = static_cast<std::uint8_t>(n);
    EXPECT_EQ(valid_payload_length(len, false), n <= 8) << n;
    const bool fd_ok =
        n <= 8 || n == 12 || n == 16 || n == 20 || n == 24 || n == 32 || n == 48 || n == 64;
    EXPECT_EQ(valid_payload_length(len, true), fd_ok) << n;
  }
  EXPECT_FALSE(valid_payload_length(65, true));
}

TEST(NodeId, RangeIsChecked) {
  EXPECT_EQ(checked_node_id(0), 0u);
  EXPECT_EQ(checked_node_id(127), 127u);
  EXPECT_THROW(checked_node_id(-1), std::invalid_argument);
  EXPECT_THROW(checked_node_id(128), std::invalid_argument);
  // The two ID blocks are disjoint for every valid node.
  EXPECT_LT(encoder_id(kMaxNodeId), actuator_id(0));
  EXPECT_LE(actuator_id(kMaxNodeId), 0x7ffu);
}

// ---- Conversions ---------------------------------------------------------------------------

TEST(Conversion, MetersToCounts) {
  // 1e10 counts/m: one count is 0.1 nm.
  EXPECT_EQ(meters_to_counts(1e-9, 1e10).counts, 10);
  EXPECT_EQ(meters_to_counts(0.1, 1e10).counts, 1000000000);
  EXPECT_EQ(meters_to_counts(-0.123456789, 1e10).counts, -1234567890);
  // Round half away from zero (0.5 and 2.5 counts are exact in binary: 2^-1 and 5·2^-1).
  EXPECT_EQ(meters_to_counts(0.5, 1.0).counts, 1);
  EXPECT_EQ(meters_to_counts(-0.5, 1.0).counts, -1);
  EXPECT_EQ(meters_to_counts(2.5, 1.0).counts, 3);
  EXPECT_EQ(meters_to_counts(0.49, 1.0).counts, 0);
  EXPECT_FALSE(meters_to_counts(1.0, 1e10).saturated);

  // 40-bit range at 1e10 counts/m is ±54.98 m.
  EXPECT_EQ(kPositionMin, -549755813888);
  EXPECT_EQ(kPositionMax, 549755813887);
  const double limit_m = std::ldexp(1.0, 39) / 1e10;
  EXPECT_NEAR(limit_m, 54.9755813888, 1e-9);
  EXPECT_FALSE(meters_to_counts(54.9, 1e10).saturated);
  auto hi = meters_to_counts(limit_m * 1.01, 1e10);
  EXPECT_TRUE(hi.saturated);
  EXPECT_EQ(hi.counts, kPositionMax);
  auto lo = meters_to_counts(-limit_m * 1.01, 1e10);
  EXPECT_TRUE(lo.saturated);
  EXPECT_EQ(lo.counts, kPositionMin);
  // The exact ends are representable.
  auto end_lo = meters_to_counts(-std::ldexp(1.0, 39), 1.0);
  EXPECT_FALSE(end_lo.saturated);
  EXPECT_EQ(end_lo.counts, kPositionMin);
  auto end_hi = meters_to_counts(std::ldexp(1.0, 39) - 1.0, 1.0);
  EXPECT_FALSE(end_hi.saturated);
  EXPECT_EQ(end_hi.counts, kPositionMax);
  auto over = meters_to_counts(std::ldexp(1.0, 39), 1.0);
  EXPECT_TRUE(over.saturated);
  EXPECT_EQ(over.counts, kPositionMax);
  EXPECT_TRUE(meters_to_counts(std::nan(""), 1e10).saturated);
  EXPECT_TRUE(meters_to_counts(INFINITY, 1e10).saturated);

  EXPECT_DOUBLE_EQ(counts_to_meters(10, 1e10), 1e-9);
  EXPECT_DOUBLE_EQ(counts_to_meters(-1234567890, 1e10), -0.123456789);
  // Quantisation error of a round trip is at most half a count.
  for (double x = -0.2; x < 0.2; x += 0.0123456789) {
    EXPECT_LE(std::abs(counts_to_meters(meters_to_counts(x, 1e10).counts, 1e10) - x), 0.5e-10);
  }
}

TEST(Conversion, NewtonsToCounts) {
  EXPECT_EQ(newtons_to_counts(1.0, 1e-6).counts, 1000000);
  EXPECT_EQ(newtons_to_counts(-2.5e-6, 1e-6).counts, -3);   // -2.5 → -3 (away from zero)
  EXPECT_FALSE(newtons_to_counts(2000.0, 1e-6).saturated);  // 2e9 < 2^31
  auto hi = newtons_to_counts(3000.0, 1e-6);
  EXPECT_TRUE(hi.saturated);
  EXPECT_EQ(hi.counts, std::numeric_limits<std::int32_t>::max());
  auto lo = newtons_to_counts(-3000.0, 1e-6);
  EXPECT_TRUE(lo.saturated);
  EXPECT_EQ(lo.counts, std::numeric_limits<std::int32_t>::min());
  auto edge = newtons_to_counts(-2147483648.0, 1.0);
  EXPECT_FALSE(edge.saturated);
  EXPECT_EQ(edge.counts, std::numeric_limits<std::int32_t>::min());
  EXPECT_TRUE(newtons_to_counts(2147483648.0, 1.0).saturated);
  EXPECT_TRUE(newtons_to_counts(std::nan(""), 1e-6).saturated);
  EXPECT_EQ(newtons_to_counts(std::nan(""), 1e-6).counts, 0);
  EXPECT_DOUBLE_EQ(counts_to_newtons(1000000, 1e-6), 1.0);
  EXPECT_DOUBLE_EQ(counts_to_newtons(-3, 1e-6), -3e-6);
}

TEST(Conversion, ScaleValidation) {
  EXPECT_NO_THROW(check_counts_per_meter(1e10));
  EXPECT_NO_THROW(check_counts_per_meter(-1e10));  // an encoder counting the other way
  EXPECT_THROW(check_counts_per_meter(0.0), std::invalid_argument);
  EXPECT_THROW(check_counts_per_meter(-0.0), std::invalid_argument);
  EXPECT_NO_THROW(check_newton_per_count(-1e-6));
  EXPECT_THROW(check_newton_per_count(0.0), std::invalid_argument);
  EXPECT_THROW(check_newton_per_count(std::nan("")), std::invalid_argument);
  EXPECT_THROW(check_newton_per_count(INFINITY), std::invalid_argument);
  EXPECT_NO_THROW(check_position_offset(-0.25));
  EXPECT_THROW(check_position_offset(INFINITY), std::invalid_argument);
  FrameScaling zero;
  zero.newton_per_count = 0.0;
  try {
    check_frame_scaling(zero);
    ADD_FAILURE() << "a zero scale was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("actuator.newton_per_count must be finite and nonzero"),
              std::string::npos)
        << e.what();
  }
}

// A reversed encoder (counts_per_meter < 0) with an offset: position = counts / cpm + offset.
// The bytes are written out by hand from that formula, each case worked in its comment.
TEST(ReversedScaling, EncoderFrameBytes) {
  FrameScaling s;
  s.counts_per_meter = -1.0e10;
  s.offset_m = 0.25;
  // 0.25 m is count 0: the offset's position.
  EXPECT_EQ(position_to_counts(0.25, s), 0);
  // 0.25 + 1e-10 m: one count toward +x is −1 count: ff ff ff ff ff.
  EXPECT_EQ(payload(encode_encoder({position_to_counts(0.25 + 1.0e-10, s), 0, 0}, 1, true)),
            (Bytes{0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x00}));
  // 0 m is (0 − 0.25)·(−1e10) = +2.5e9 = 0x009502f900 counts: 00 f9 02 95 00, seq 0x1234,
  // drive enabled.
  EXPECT_EQ(payload(encode_encoder({position_to_counts(0.0, s), 0x1234, 0x04}, 1, true)),
            (Bytes{0x00, 0xf9, 0x02, 0x95, 0x00, 0x34, 0x12, 0x04}));
  // 0.5 m is −2.5e9 counts = 2^40 − 2.5e9 = 0xff6afd0700: 00 07 fd 6a ff.
  EXPECT_EQ(payload(encode_encoder({position_to_counts(0.5, s), 0, 0}, 1, true)),
            (Bytes{0x00, 0x07, 0xfd, 0x6a, 0xff, 0x00, 0x00, 0x00}));
  // And back: the decoded counts give the positions (the two ends exactly: 2.5e9 / −1e10 is
  // −0.25 exactly).
  EncoderMessage m;
  ASSERT_EQ(decode_encoder(encode_encoder({position_to_counts(0.0, s), 0, 0}, 1, true), 1, m),
            DecodeStatus::kOk);
  EXPECT_EQ(m.position_counts, 2500000000);
  EXPECT_EQ(counts_to_position(m.position_counts, s), 0.0);
  EXPECT_EQ(counts_to_position(-2500000000, s), 0.5);
  // The field's range in metres swaps its ends with the sign: count 2^39 − 1 is the lowest
  // position, −2^39 the highest.
  EXPECT_LT(counts_to_position(kPositionMax, s), counts_to_position(kPositionMin, s));
  EXPECT_EQ(position_to_counts(-1.0e3, s), kPositionMax);  // saturates at the far end
  EXPECT_EQ(position_to_counts(1.0e3, s), kPositionMin);
}

TEST(ReversedScaling, ActuatorFrameBytes) {
  FrameScaling s;
  s.newton_per_count = -1.0e-6;
  // +1 N is −1e6 counts = 0xfff0bdc0: c0 bd f0 ff.
  const CanFrame f = encode_actuator({force_to_counts(1.0, s), 0xbeef, true}, 1, true);
  EXPECT_EQ(payload(f), (Bytes{0xc0, 0xbd, 0xf0, 0xff, 0xef, 0xbe, 0x01, 0x00}));
  // −2.5e-6 N is +2.5 counts, rounded away from zero to 3.
  EXPECT_EQ(force_to_counts(-2.5e-6, s), 3);
  ActuatorMessage m;
  ASSERT_EQ(decode_actuator(f, 1, m), DecodeStatus::kOk);
  EXPECT_DOUBLE_EQ(counts_to_force(m.force_counts, s), 1.0);
  // Saturation: +3000 N goes to the negative end of the field.
  EXPECT_EQ(force_to_counts(3000.0, s), std::numeric_limits<std::int32_t>::min());
  EXPECT_EQ(force_to_counts(-3000.0, s), std::numeric_limits<std::int32_t>::max());
}

// A reversed sign changes the counts and nothing else: the quantised values are the default
// scaling's bit for bit (round() is symmetric, x / −s = −(x / s) exactly).
TEST(ReversedScaling, QuantisesBitForBitLikeTheDefault) {
  const FrameScaling plain;
  FrameScaling reversed;
  reversed.counts_per_meter = -plain.counts_per_meter;
  reversed.newton_per_count = -plain.newton_per_count;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> position(-0.5, 0.5);
  std::uniform_real_distribution<double> force(-2000.0, 2000.0);
  for (int i = 0; i < 10000; ++i) {
    const double x = position(rng);
    const double f = force(rng);
    EXPECT_EQ(position_to_counts(x, reversed), -position_to_counts(x, plain));
    EXPECT_EQ(quantize_position(x, reversed), quantize_position(x, plain));
    EXPECT_EQ(force_to_counts(f, reversed), -force_to_counts(f, plain));
    EXPECT_EQ(quantize_force(f, reversed), quantize_force(f, plain));
  }
  // An offset moves the grid with it: within half a count of the position, and on the same
  // grid shifted by offset_m.
  FrameScaling shifted = reversed;
  shifted.offset_m = 0.0123;
  for (int i = 0; i < 1000; ++i) {
    const double x = position(rng);
    EXPECT_LE(std::fabs(quantize_position(x, shifted) - x), 0.5e-10 + 4e-16);
  }
}

// ---- Error frames (synthesised: vcan cannot carry them) ---------------------------------

TEST(ErrorFrame, DecodesBusOffPassiveAndController) {
  CanFrame f;
  f.error = true;
  f.length = 8;
  f.id = CanErrorClass::kBusOff;
  auto info = decode_error_frame(f);
  EXPECT_TRUE(info.is_error_frame);
  EXPECT_TRUE(info.bus_off);
  EXPECT_FALSE(info.error_passive);
  EXPECT_FALSE(info.controller_problem);

  f.id = CanErrorClass::kController;
  f.data[1] = CanControllerStatus::kTxPassive;
  info = decode_error_frame(f);
  EXPECT_FALSE(info.bus_off);
  EXPECT_TRUE(info.controller_problem);
  EXPECT_TRUE(info.error_passive);
  EXPECT_EQ(info.controller_status, CanControllerStatus::kTxPassive);

  f.data[1] = CanControllerStatus::kRxPassive;
  EXPECT_TRUE(decode_error_frame(f).error_passive);
  f.data[1] = CanControllerStatus::kRxWarning | CanControllerStatus::kRxOverflow;
  info = decode_error_frame(f);
  EXPECT_TRUE(info.controller_problem);
  EXPECT_FALSE(info.error_passive);

  f.id = CanErrorClass::kRestarted;
  EXPECT_TRUE(decode_error_frame(f).restarted);

  CanFrame data = encode_encoder({1, 1, 0}, 1, true);
  EXPECT_FALSE(decode_error_frame(data).is_error_frame);
}

// ---- Sequence tracking and classification ----------------------------------------------

TEST(Sequence, WrapGapDuplicate) {
  SequenceTracker t;
  EXPECT_EQ(t.rt_observe(65534), SequenceResult::kFirst);
  EXPECT_EQ(t.rt_observe(65535), SequenceResult::kInOrder);
  EXPECT_EQ(t.rt_observe(0), SequenceResult::kInOrder);  // wraps 65535 → 0
  EXPECT_EQ(t.rt_observe(1), SequenceResult::kInOrder);
  EXPECT_EQ(t.rt_observe(1), SequenceResult::kDuplicate);
  EXPECT_EQ(t.last_gap(), 0);
  EXPECT_EQ(t.rt_observe(4), SequenceResult::kGap);
  EXPECT_EQ(t.last_gap(), 2);
  EXPECT_EQ(t.last_sequence(), 4);
  EXPECT_EQ(t.rt_observe(5), SequenceResult::kInOrder);  // resynchronised
  EXPECT_EQ(t.last_gap(), 0);
  // The old 8-bit wrap is no wrap any more: 255 → 256 is in order.
  t.reset();
  EXPECT_EQ(t.rt_observe(255), SequenceResult::kFirst);
  EXPECT_EQ(t.rt_observe(256), SequenceResult::kInOrder);
  t.reset();
  EXPECT_EQ(t.rt_observe(77), SequenceResult::kFirst);
}

TEST(Sequence, ForwardJumpsAcrossTheWrapCountTheLostFrames) {
  SequenceTracker t;
  EXPECT_EQ(t.rt_observe(65530), SequenceResult::kFirst);
  EXPECT_EQ(t.rt_observe(3), SequenceResult::kGap);  // 65530 → 3: 65531..65535, 0..2 lost
  EXPECT_EQ(t.last_gap(), 8);
  EXPECT_EQ(t.last_sequence(), 3);
  EXPECT_EQ(t.rt_observe(4), SequenceResult::kInOrder);
  // The largest forward jump, d = 32767: 32766 frames lost.
  EXPECT_EQ(t.rt_observe(static_cast<std::uint16_t>(4 + 32767)), SequenceResult::kGap);
  EXPECT_EQ(t.last_gap(), 32766);
}

TEST(Sequence, OlderFramesAreBehindAndDoNotMoveTheTracker) {
  SequenceTracker t;
  EXPECT_EQ(t.rt_observe(10), SequenceResult::kFirst);
  EXPECT_EQ(t.rt_observe(11), SequenceResult::kInOrder);
  // One step back (d = 65535): reordered, not 65534 lost frames.
  EXPECT_EQ(t.rt_observe(10), SequenceResult::kBehind);
  EXPECT_EQ(t.last_gap(), 0);
  EXPECT_EQ(t.last_sequence(), 11);
  EXPECT_EQ(t.rt_observe(12), SequenceResult::kInOrder);  // the newest was kept
  // d = 32768 exactly is the first "behind" value of the half-range rule.
  EXPECT_EQ(t.rt_observe(static_cast<std::uint16_t>(12 + 32768)), SequenceResult::kBehind);
  EXPECT_EQ(t.last_sequence(), 12);
  // Behind across the wrap: newest 2, then 65535 (three back).
  t.reset();
  EXPECT_EQ(t.rt_observe(1), SequenceResult::kFirst);
  EXPECT_EQ(t.rt_observe(2), SequenceResult::kInOrder);
  EXPECT_EQ(t.rt_observe(65535), SequenceResult::kBehind);
  EXPECT_EQ(t.rt_observe(3), SequenceResult::kInOrder);
}

TEST(Classifier, CountsEachKindOnce) {
  EncoderFrameClassifier c(1);
  EncoderMessage m;
  auto enc = [](std::uint16_t seq) { return encode_encoder({100 + seq, seq, 0}, 1, true); };
  EXPECT_EQ(c.rt_classify(enc(10), m), FrameKind::kOk);
  EXPECT_EQ(m.position_counts, 110);
  EXPECT_EQ(c.rt_classify(enc(11), m), FrameKind::kOk);
  EXPECT_EQ(c.rt_classify(enc(11), m), FrameKind::kDuplicate);
  EXPECT_EQ(c.rt_classify(enc(14), m), FrameKind::kSequenceJump);
  EXPECT_EQ(m.sequence, 14);  // content delivered: the newest sample
  EXPECT_EQ(c.last_gap(), 2);
  EXPECT_EQ(c.rt_classify(enc(15), m), FrameKind::kOk);
  EXPECT_EQ(c.last_gap(), 0);
  EXPECT_EQ(c.rt_classify(enc(13), m), FrameKind::kBehind);  // a reordered old frame
  EXPECT_EQ(c.last_gap(), 0);

  CanFrame f = enc(16);
  f.length = 6;
  EXPECT_EQ(c.rt_classify(f, m), FrameKind::kWrongLength);
  f = enc(16);
  f.remote = true;
  EXPECT_EQ(c.rt_classify(f, m), FrameKind::kWrongFlags);
  f = enc(16);
  f.data[7] = 0x80;
  EXPECT_EQ(c.rt_classify(f, m), FrameKind::kReservedBits);
  f = enc(16);
  f.id = 0x123;
  EXPECT_EQ(c.rt_classify(f, m), FrameKind::kOtherId);
  // Rejected and behind frames do not advance the sequence: 16 is still in order.
  EXPECT_EQ(c.rt_classify(enc(16), m), FrameKind::kOk);
  EXPECT_EQ(c.rt_classify(enc(20), m), FrameKind::kSequenceJump);  // 17..19 lost
  EXPECT_EQ(c.last_gap(), 3);

  const FrameCounters n = c.counters();
  EXPECT_EQ(n.ok, 4u);
  EXPECT_EQ(n.duplicate, 1u);
  EXPECT_EQ(n.sequence_jump, 2u);
  EXPECT_EQ(n.behind, 1u);
  EXPECT_EQ(n.wrong_length, 1u);
  EXPECT_EQ(n.wrong_flags, 1u);
  EXPECT_EQ(n.reserved_bits, 1u);
  EXPECT_EQ(n.other_id, 1u);
  EXPECT_EQ(n.total(), 12u);
  EXPECT_EQ(n.lost_frames, 5u);  // 2 + 3; not a frame count, not in total()

  c.rt_reset_sequence();
  EXPECT_EQ(c.rt_classify(enc(200), m), FrameKind::kOk);

  EXPECT_THROW(EncoderFrameClassifier(200), std::invalid_argument);
}

TEST(Classifier, SequenceWrapsInOrderThroughTheClassifier) {
  EncoderFrameClassifier c(1);
  EncoderMessage m;
  for (std::uint32_t k = 65530; k < 65530 + 12; ++k) {
    const auto seq = static_cast<std::uint16_t>(k);
    EXPECT_EQ(c.rt_classify(encode_encoder({0, seq, 0}, 1, false), m), FrameKind::kOk) << k;
    EXPECT_EQ(m.sequence, seq);
  }
  EXPECT_EQ(c.counters().ok, 12u);
  EXPECT_EQ(c.counters().lost_frames, 0u);
}

TEST(Classifier, CountersVisitListsEveryFieldOnce) {
  FrameCounters n;
  n.ok = 1;
  n.wrong_length = 2;
  n.wrong_flags = 3;
  n.reserved_bits = 4;
  n.sequence_jump = 5;
  n.duplicate = 6;
  n.other_id = 7;
  n.behind = 8;
  n.lost_frames = 100;
  std::vector<std::string> names;
  std::uint64_t sum = 0;
  n.visit([&](const char* name, std::uint64_t value) {
    names.emplace_back(name);
    sum += value;
  });
  EXPECT_EQ(names, (std::vector<std::string>{"ok", "wrong_length", "wrong_flags", "reserved_bits",
                                             "sequence_jump", "duplicate", "other_id", "behind",
                                             "lost_frames"}));
  EXPECT_EQ(sum, 136u);
  EXPECT_EQ(n.total(), 36u);  // lost_frames is not a frame
}

TEST(Classifier, Actuator) {
  ActuatorFrameClassifier c(2);
  ActuatorMessage m;
  EXPECT_EQ(c.drive_classify(encode_actuator({-5, 9, true}, 2, false), m), FrameKind::kOk);
  EXPECT_EQ(m.force_counts, -5);
  // Same sequence again is fine on the actuator side (timer mode may reuse a sample).
  EXPECT_EQ(c.drive_classify(encode_actuator({-5, 9, true}, 2, false), m), FrameKind::kOk);
  CanFrame e = encode_actuator({1, 1, true}, 2, true);
  e.error = true;
  EXPECT_EQ(c.drive_classify(e, m), FrameKind::kWrongFlags);
  EXPECT_EQ(c.drive_classify(encode_encoder({1, 1, 0}, 2, true), m), FrameKind::kOtherId);
  const FrameCounters n = c.counters();
  EXPECT_EQ(n.ok, 2u);
  EXPECT_EQ(n.wrong_flags, 1u);
  EXPECT_EQ(n.other_id, 1u);
  EXPECT_EQ(n.total(), 4u);
}

}  // namespace
}  // namespace stagectl
