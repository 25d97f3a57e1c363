// Frame bit times against lengths added up by hand, field by field (the widths of the Linux
// kernel's include/linux/can/length.h; docs/bus.md), the bus loads of the protocol's two
// frames per cycle, and the budget and transport delay derived from a configuration.

#include <gtest/gtest.h>

#include <array>
#include <stdexcept>
#include <vector>

#include "stagectl/can/bus_timing.hpp"
#include "stagectl/can/frame.hpp"
#include "stagectl/config/derived.hpp"

namespace stagectl {
namespace {

CanBusFormat classic(double bitrate = 1.0e6) {
  return {false, false, bitrate, bitrate};
}
CanBusFormat fd(double bitrate, double data_bitrate, bool brs = true) {
  return {true, brs, bitrate, data_bitrate};
}

// The worst case of stuffing by hand: one stuff bit after each four bits that follow the
// first (L + (L - 1) / 4 for L bits).
constexpr int stuffed_by_hand(int bits) {
  return bits + (bits - 1) / 4;
}

TEST(FrameBits, ClassicByHand) {
  // SOF 1 + identifier 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 = 19 header bits; data 8 n;
  // CRC 15 + CRC delimiter 1 = 16; ACK slot 1 + ACK delimiter 1 + EOF 7 + intermission 3 = 12.
  // Without stuffing 19 + 8 n + 16 + 12 = 47 + 8 n:
  //   n = 0: 47, n = 1: 55, n = 4: 79, n = 8: 111.
  // Worst-case stuffing over the 35 + 8 n bits from SOF to the CRC delimiter:
  //   n = 0: 35 + 34/4 = 35 + 8 = 43, + 12 = 55
  //   n = 1: 43 + 42/4 = 43 + 10 = 53, + 12 = 65
  //   n = 4: 67 + 66/4 = 67 + 16 = 83, + 12 = 95
  //   n = 8: 99 + 98/4 = 99 + 24 = 123, + 12 = 135
  struct Case {
    int payload, plain, worst;
  };
  for (const Case c : {Case{0, 47, 55}, Case{1, 55, 65}, Case{4, 79, 95}, Case{8, 111, 135}}) {
    const FrameBits plain = frame_bits(classic(), c.payload, Stuffing::kNone);
    const FrameBits worst = frame_bits(classic(), c.payload, Stuffing::kWorstCase);
    EXPECT_EQ(plain.nominal, c.plain) << c.payload;
    EXPECT_EQ(plain.data, 0) << c.payload;
    EXPECT_EQ(worst.nominal, c.worst) << c.payload;
    EXPECT_EQ(worst.data, 0) << c.payload;
    EXPECT_EQ(worst.nominal, stuffed_by_hand(35 + 8 * c.payload) + 12) << c.payload;
  }
}

TEST(FrameBits, FdWithBitRateSwitchByHand) {
  // Nominal rate: SOF 1 + identifier 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1 = 17, then
  //   CRC delimiter 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + intermission 3 = 13: 30 bits;
  //   worst case: 17 + 16/4 = 21 stuff-bit-inclusive, + 13 = 34.
  // Data rate: ESI 1 + DLC 4 = 5, data 8 n, CRC field without its delimiter:
  //   stuff count 4 + CRC17 17 + fixed stuff bits 6 = 27 (n <= 16),
  //   stuff count 4 + CRC21 21 + fixed stuff bits 7 = 32 (n > 16).
  //   n = 0: 5 + 0 + 27 = 32,  n = 8: 5 + 64 + 27 = 96,  n = 12: 5 + 96 + 27 = 128,
  //   n = 20: 5 + 160 + 32 = 197,  n = 64: 5 + 512 + 32 = 549.
  // Worst case: the 22 + 8 n header and data bits stuffed, less the 21 counted as nominal:
  //   n = 0:  22 + 21/4 = 27,   27 - 21 = 6,    + 27 = 33
  //   n = 8:  86 + 85/4 = 107,  107 - 21 = 86,  + 27 = 113
  //   n = 12: 118 + 117/4 = 147, 147 - 21 = 126, + 27 = 153
  //   n = 20: 182 + 181/4 = 227, 227 - 21 = 206, + 32 = 238
  //   n = 64: 534 + 533/4 = 667, 667 - 21 = 646, + 32 = 678
  struct Case {
    int payload, data_plain, data_worst;
  };
  const CanBusFormat f = fd(1.0e6, 8.0e6);
  for (const Case c : {Case{0, 32, 33}, Case{8, 96, 113}, Case{12, 128, 153}, Case{20, 197, 238},
                       Case{64, 549, 678}}) {
    const FrameBits plain = frame_bits(f, c.payload, Stuffing::kNone);
    const FrameBits worst = frame_bits(f, c.payload, Stuffing::kWorstCase);
    EXPECT_EQ(plain.nominal, 30) << c.payload;
    EXPECT_EQ(plain.data, c.data_plain) << c.payload;
    EXPECT_EQ(worst.nominal, 34) << c.payload;
    EXPECT_EQ(worst.data, c.data_worst) << c.payload;
    EXPECT_EQ(worst.total(), stuffed_by_hand(22 + 8 * c.payload) + (c.payload <= 16 ? 28 : 33) + 12)
        << c.payload;
  }
}

TEST(FrameBits, FdWithoutBitRateSwitchByHand) {
  // All at the nominal rate: header 22 (SOF 1, identifier 11, RRS, IDE, FDF, res, BRS, ESI
  // 1 each, DLC 4) + data 8 n + CRC field (stuff count 4 + CRC17 17 + delimiter 1 + fixed
  // stuff bits 6 = 28; with CRC21: 4 + 21 + 1 + 7 = 33) + ACK 1 + ACK delimiter 1 + EOF 7 +
  // intermission 3 = 12:
  //   n = 0: 22 + 28 + 12 = 62,  n = 8: 22 + 64 + 28 + 12 = 126,
  //   n = 24: 22 + 192 + 33 + 12 = 259,  n = 64: 22 + 512 + 33 + 12 = 579.
  // Worst case, the 22 + 8 n bits stuffed:
  //   n = 0: 27 + 28 + 12 = 67,  n = 8: 107 + 28 + 12 = 147,
  //   n = 24: 214 + 213/4 = 267, + 33 + 12 = 312,  n = 64: 667 + 33 + 12 = 712.
  struct Case {
    int payload, plain, worst;
  };
  const CanBusFormat f = fd(1.0e6, 8.0e6, false);
  for (const Case c :
       {Case{0, 62, 67}, Case{8, 126, 147}, Case{24, 259, 312}, Case{64, 579, 712}}) {
    const FrameBits plain = frame_bits(f, c.payload, Stuffing::kNone);
    const FrameBits worst = frame_bits(f, c.payload, Stuffing::kWorstCase);
    EXPECT_EQ(plain.nominal, c.plain) << c.payload;
    EXPECT_EQ(plain.data, 0) << c.payload;
    EXPECT_EQ(worst.nominal, c.worst) << c.payload;
    EXPECT_EQ(worst.data, 0) << c.payload;
  }
}

TEST(FrameBits, TheBitRateSwitchOnlyMovesBits) {
  // The same frame with and without BRS has the same bits; at equal rates the same time.
  for (int n : {0, 1, 8, 12, 16, 20, 32, 64}) {
    for (Stuffing s : {Stuffing::kNone, Stuffing::kWorstCase}) {
      const FrameBits with = frame_bits(fd(1.0e6, 1.0e6), n, s);
      const FrameBits without = frame_bits(fd(1.0e6, 1.0e6, false), n, s);
      EXPECT_EQ(with.total(), without.total()) << n;
      EXPECT_DOUBLE_EQ(frame_time_s(fd(1.0e6, 1.0e6), with),
                       frame_time_s(fd(1.0e6, 1.0e6, false), without))
          << n;
    }
  }
}

TEST(FrameBits, RefusesLengthsTheFormatCannotCarry) {
  for (int n : {-1, 9, 64})
    EXPECT_THROW(frame_bits(classic(), n, Stuffing::kNone), std::invalid_argument) << n;
  for (int n : {-1, 9, 13, 33, 65}) {
    EXPECT_THROW(frame_bits(fd(1.0e6, 8.0e6), n, Stuffing::kNone), std::invalid_argument) << n;
  }
  EXPECT_THROW(frame_time_s(classic(0.0), FrameBits{100, 0}), std::invalid_argument);
  EXPECT_THROW(frame_time_s(fd(1.0e6, 0.0), FrameBits{30, 96}), std::invalid_argument);
  const std::array<int, 1> one{8};
  EXPECT_THROW(bus_load(classic(), one, 0.0, Stuffing::kNone), std::invalid_argument);
}

TEST(FrameBits, GrowWithThePayload) {
  const std::vector<CanBusFormat> formats = {classic(), fd(1.0e6, 8.0e6), fd(5.0e5, 2.0e6),
                                             fd(1.0e6, 8.0e6, false)};
  for (const CanBusFormat& f : formats) {
    for (Stuffing s : {Stuffing::kNone, Stuffing::kWorstCase}) {
      double last_time = 0.0;
      int last_bits = 0;
      for (int n = 0; n <= 64; ++n) {
        if (!valid_payload_length(static_cast<std::uint8_t>(n), f.fd)) continue;
        const FrameBits b = frame_bits(f, n, s);
        const double t = frame_time_s(f, b);
        EXPECT_GT(b.total(), last_bits) << n;
        EXPECT_GT(t, last_time) << n;
        last_bits = b.total();
        last_time = t;
        // Stuffing only adds bits.
        EXPECT_GE(frame_bits(f, n, Stuffing::kWorstCase).total(),
                  frame_bits(f, n, Stuffing::kNone).total());
      }
    }
  }
}

// One 8-byte encoder frame and one 8-byte actuator frame per cycle at 10 kHz (period 100 us).
constexpr std::array<int, 2> kCycle{8, 8};
constexpr double kRate = 10000.0;

TEST(BusLoad, ClassicAtOneMegabitIsOverTwiceTheBus) {
  // 2 · 111 bits at 1 Mbit/s = 222 us per 100 us; worst case 2 · 135 = 270 us.
  EXPECT_NEAR(bus_load(classic(), kCycle, kRate, Stuffing::kNone), 2.0 * 111 / 1e6 * kRate, 1e-12);
  EXPECT_NEAR(bus_load(classic(), kCycle, kRate, Stuffing::kWorstCase), 2.0 * 135 / 1e6 * kRate,
              1e-12);
  EXPECT_GT(bus_load(classic(), kCycle, kRate, Stuffing::kNone), 2.0);
}

TEST(BusLoad, FdAtOneAndFiveMegabitIsAboutTheWholeBus) {
  // Per frame 30 bits at 1 Mbit/s + 96 at 5 Mbit/s = 30 + 19.2 = 49.2 us: 98.4 % for two;
  // worst case 34 + 113 / 5 = 56.6 us: 113.2 %.
  const CanBusFormat f = fd(1.0e6, 5.0e6);
  EXPECT_NEAR(bus_load(f, kCycle, kRate, Stuffing::kNone), 2.0 * (30e-6 + 96 / 5e6) * kRate, 1e-12);
  EXPECT_NEAR(bus_load(f, kCycle, kRate, Stuffing::kWorstCase), 2.0 * (34e-6 + 113 / 5e6) * kRate,
              1e-12);
  EXPECT_NEAR(bus_load(f, kCycle, kRate, Stuffing::kNone), 1.0, 0.02);
}

TEST(BusLoad, FdAtOneAndEightMegabitIs84To96Percent) {
  // 30 us + 96 / 8 = 12 us = 42 us per frame: 84 %; worst case 34 + 113 / 8 = 48.125 us:
  // 96.25 %.
  const CanBusFormat f = fd(1.0e6, 8.0e6);
  EXPECT_NEAR(bus_load(f, kCycle, kRate, Stuffing::kNone), 0.84, 1e-12);
  EXPECT_NEAR(bus_load(f, kCycle, kRate, Stuffing::kWorstCase), 0.9625, 1e-12);
}

TEST(BusLoad, ASlowBusIsOverloaded) {
  // fd: false, bitrate: 125000 at 10 kHz: 2 · 111 bits / 125 kbit/s = 1.776 ms per 100 us.
  EXPECT_NEAR(bus_load(classic(125000.0), kCycle, kRate, Stuffing::kNone), 17.76, 1e-9);
  // At 1 kHz the same bus carries the two frames: 2 · 135 / 125000 · 1000 = 2.16 > 1 still;
  // at 250 Hz 0.54.
  EXPECT_GT(bus_load(classic(125000.0), kCycle, 1000.0, Stuffing::kWorstCase), 1.0);
  EXPECT_NEAR(bus_load(classic(125000.0), kCycle, 250.0, Stuffing::kWorstCase), 0.54, 1e-12);
}

// ---- From the configuration (config/derived.hpp) ------------------------------------------

ControllerConfig config_on(const std::string& interface) {
  ControllerConfig c;
  c.loop.rate_hz = kRate;
  c.can.interface = interface;
  return c;
}

TEST(BusBudget, OneBusCarriesBothFrames) {
  const ControllerConfig c = config_on("can0");
  const std::vector<BusBudget> buses = bus_budgets(c);
  ASSERT_EQ(buses.size(), 1u);
  EXPECT_EQ(buses[0].interface, "can0");
  EXPECT_EQ(buses[0].key, "can.interface");
  ASSERT_EQ(buses[0].frames.size(), 2u);
  EXPECT_EQ(buses[0].frames[0].name, "encoder");
  EXPECT_EQ(buses[0].frames[1].name, "actuator");
  // The defaults: CAN FD, BRS, 1/8 Mbit/s.
  EXPECT_NEAR(buses[0].load, 0.84, 1e-12);
  EXPECT_NEAR(buses[0].load_worst, 0.9625, 1e-12);
  EXPECT_GT(buses[0].load_worst, kBusLoadWarning);
  EXPECT_LE(buses[0].load_worst, kBusLoadLimit);
  EXPECT_FALSE(bus_load_warning(buses[0], c).empty());
}

TEST(BusBudget, TwoBusesCarryOneFrameEach) {
  ControllerConfig c = config_on("can0");
  c.can.rx_interface = "can1";
  c.can.tx_interface = "can2";
  const std::vector<BusBudget> buses = bus_budgets(c);
  ASSERT_EQ(buses.size(), 2u);
  EXPECT_EQ(buses[0].interface, "can1");
  EXPECT_EQ(buses[0].key, "can.rx_interface");
  EXPECT_EQ(buses[0].frames.at(0).name, "encoder");
  EXPECT_EQ(buses[1].interface, "can2");
  EXPECT_EQ(buses[1].key, "can.tx_interface");
  EXPECT_EQ(buses[1].frames.at(0).name, "actuator");
  for (const BusBudget& b : buses) {
    ASSERT_EQ(b.frames.size(), 1u);
    EXPECT_NEAR(b.load_worst, 0.48125, 1e-12);
    EXPECT_TRUE(bus_load_warning(b, c).empty());
  }
  // Only one of them given: the other direction stays on can.interface.
  c.can.rx_interface.clear();
  const std::vector<BusBudget> split = bus_budgets(c);
  ASSERT_EQ(split.size(), 2u);
  EXPECT_EQ(split[0].interface, "can0");
  EXPECT_EQ(split[0].key, "can.interface");
  // Both named the same: one bus.
  c.can.rx_interface = "can2";
  EXPECT_EQ(bus_budgets(c).size(), 1u);
}

TEST(BusBudget, DescribesTheKeysAndNumbers) {
  ControllerConfig c = config_on("can0");
  c.can.data_bitrate = 5000000;
  const std::string text = describe_bus_load(bus_budgets(c).at(0), c);
  for (const char* part :
       {"can0", "113.2 %", "98.4 %", "56.6 us", "can.fd true", "can.brs true",
        "can.bitrate 1000000", "can.data_bitrate 5000000", "loop.rate_hz 10000", "100 us"}) {
    EXPECT_NE(text.find(part), std::string::npos) << part << " in " << text;
  }
}

TEST(TransportDelay, IsTheTwoWorstCaseFramesAndThePhase) {
  ControllerConfig c = config_on("can0");
  c.loop.clock = LoopParams::Clock::kTimer;
  c.loop.rx_phase_us = 20.0;
  // 48.125 us + 20 us + 48.125 us (FD 1/8 Mbit/s, worst case).
  EXPECT_NEAR(transport_delay_s(c), 116.25e-6, 1e-15);
  // The encoder clock starts the cycle at the frame: no phase.
  c.loop.clock = LoopParams::Clock::kEncoder;
  EXPECT_NEAR(transport_delay_s(c), 96.25e-6, 1e-15);
  // A slower tx bus delays only the actuator frame: 34 us + 113 / 2 us = 90.5 us.
  c.can.tx_interface = "can1";
  c.can.data_bitrate = 2000000;
  EXPECT_NEAR(transport_delay_s(c), 2.0 * 90.5e-6, 1e-15);
  // With the delay in the plant: delay_samples grows by τ / Ts.
  PlantParams p;
  p.delay_samples = 0.5;
  EXPECT_NEAR(with_transport_delay(p, c).delay_samples, 0.5 + 2.0 * 90.5e-6 * kRate, 1e-12);
}

TEST(TransportDelay, IsZeroOnTheInProcessBusAndVcan) {
  for (const char* name : {"virtual", "vcan0", "vcan12"}) {
    ControllerConfig c = config_on(name);
    c.loop.clock = LoopParams::Clock::kTimer;
    EXPECT_TRUE(zero_time_interface(name)) << name;
    EXPECT_EQ(transport_delay_s(c), 0.0) << name;
  }
  EXPECT_FALSE(zero_time_interface("can0"));
  EXPECT_FALSE(zero_time_interface("xvcan0"));
  // The in-process buses: virtual, and virtual with digits beside it.
  for (const char* name : {"virtual", "virtual1", "virtual12"}) {
    EXPECT_TRUE(in_process_interface(name)) << name;
    EXPECT_TRUE(zero_time_interface(name)) << name;
  }
  for (const char* name : {"virtualx", "virtual1a", "xvirtual", "vcan0", "can0", ""}) {
    EXPECT_FALSE(in_process_interface(name)) << name;
  }
  // vcan one way, a real bus the other: only the real bus's frame (and the phase) count.
  ControllerConfig c = config_on("vcan0");
  c.loop.clock = LoopParams::Clock::kTimer;
  c.can.tx_interface = "can0";
  EXPECT_NEAR(transport_delay_s(c), 20e-6 + 48.125e-6, 1e-15);
}

}  // namespace
}  // namespace stagectl
