// SplitTransport (stagectl/can/linux/split_transport.hpp) over two in-process VirtualBus
// instances: sends go on the tx bus only, receives come from the rx bus only, the tx bus's
// error frames move the link state, the link state is the worse of the two, the counters add
// up, rt_* allocate nothing; and the daemon with its embedded drive over two buses
// (can.tx_interface: virtual1) reproduces `stagectl sim` exactly, as over one bus.

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <nlohmann/json.hpp>

#include "stagectl/can/linux/split_transport.hpp"
#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/alloc_guard.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

constexpr std::uint32_t kTxId = 0x201;  // what the split side sends
constexpr std::uint32_t kRxId = 0x181;  // what it receives

CanFrame data_frame(std::uint32_t id, std::uint8_t tag) {
  CanFrame f;
  f.id = id;
  f.length = 8;
  f.data[0] = tag;
  return f;
}

// A bus-off error frame as a controller reports it (CAN_ERR_BUSOFF in the identifier).
CanFrame bus_off_frame() {
  CanFrame f;
  f.error = true;
  f.id = CanErrorClass::kBusOff;
  f.length = 8;
  return f;
}

struct TwoBuses {
  VirtualBus tx_bus;
  VirtualBus rx_bus;
  // The peer's view of each bus: it hears what we send on tx_bus and talks to us on rx_bus.
  std::unique_ptr<CanTransport> tx_peer = tx_bus.open_endpoint({});
  std::unique_ptr<CanTransport> rx_peer = rx_bus.open_endpoint({});
  SplitTransport split{tx_bus.open_endpoint({kTxId}), rx_bus.open_endpoint({kRxId})};
};

TEST(SplitTransport, SendsOnTxBusOnlyAndReceivesFromRxBusOnly) {
  TwoBuses b;
  for (int i = 0; i < 10; ++i) {
    ASSERT_EQ(b.split.rt_send(data_frame(kTxId, static_cast<std::uint8_t>(i))), TxStatus::kOk);
  }
  CanFrame f;
  for (int i = 0; i < 10; ++i) {
    ASSERT_EQ(b.tx_peer->rt_receive(f, 0), RxStatus::kFrame);
    EXPECT_EQ(f.id, kTxId);
    EXPECT_EQ(f.data[0], i);
  }
  EXPECT_EQ(b.tx_peer->rt_receive(f, 0), RxStatus::kTimeout);
  EXPECT_EQ(b.rx_peer->rt_receive(f, 0), RxStatus::kTimeout);  // nothing went out on rx

  // A frame on the rx bus reaches us; the same identifier on the tx bus does not.
  ASSERT_EQ(b.rx_peer->rt_send(data_frame(kRxId, 7)), TxStatus::kOk);
  ASSERT_EQ(b.tx_peer->rt_send(data_frame(kRxId, 8)), TxStatus::kOk);
  std::int64_t stamp = 0;
  ASSERT_EQ(b.split.rt_receive(f, 0, &stamp), RxStatus::kFrame);
  EXPECT_EQ(f.data[0], 7);
  EXPECT_GT(stamp, 0);
  EXPECT_EQ(b.split.rt_receive(f, 0), RxStatus::kTimeout);
  // Waits on the rx bus for the timeout.
  EXPECT_EQ(b.split.rt_receive(f, 2'000'000), RxStatus::kTimeout);

  const TransportCounters tx = b.split.tx_counters();
  const TransportCounters rx = b.split.rx_counters();
  EXPECT_EQ(tx.tx_frames, 10u);
  EXPECT_EQ(tx.rx_frames, 0u);  // kRxId on the tx bus is not in its filter
  EXPECT_EQ(rx.tx_frames, 0u);
  EXPECT_EQ(rx.rx_frames, 1u);
  const TransportCounters sum = b.split.counters();
  EXPECT_EQ(sum.tx_frames, 10u);
  EXPECT_EQ(sum.rx_frames, 1u);
}

TEST(SplitTransport, LinkStateIsTheWorseOfTheTwo) {
  TwoBuses b;
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kOk);
  VirtualBus::inject_link_state(b.split.rx(), LinkState::kErrorPassive);
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kErrorPassive);
  VirtualBus::inject_link_state(b.split.tx(), LinkState::kBusOff);
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kBusOff);
  EXPECT_EQ(b.split.tx_link_state(), LinkState::kBusOff);
  EXPECT_EQ(b.split.rx_link_state(), LinkState::kErrorPassive);
  VirtualBus::inject_link_state(b.split.tx(), LinkState::kOk);
  VirtualBus::inject_link_state(b.split.rx(), LinkState::kNoDevice);
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kNoDevice);

  // Every pair: the result is one of the two, and never better than either.
  const LinkState all[] = {LinkState::kOk, LinkState::kErrorPassive, LinkState::kBusOff,
                           LinkState::kNetDown, LinkState::kNoDevice};
  for (LinkState a : all) {
    for (LinkState c : all) {
      const LinkState w = worse_link_state(a, c);
      EXPECT_TRUE(w == a || w == c);
      EXPECT_GE(link_state_severity(w), link_state_severity(a));
      EXPECT_GE(link_state_severity(w), link_state_severity(c));
      EXPECT_EQ(w, worse_link_state(c, a));
    }
  }
  EXPECT_EQ(worse_link_state(LinkState::kNetDown, LinkState::kBusOff), LinkState::kBusOff);
}

// The tx bus's bus-off reaches the tx endpoint's receive side, which only rt_send's drain reads:
// the split's link state must follow it, and the rx side must stay ok.
TEST(SplitTransport, TxBusErrorFramesMoveTheLinkStateThroughTheSendDrain) {
  TwoBuses b;
  ASSERT_EQ(b.tx_peer->rt_send(bus_off_frame()), TxStatus::kOk);
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kOk);  // not read yet
  ASSERT_EQ(b.split.rt_send(data_frame(kTxId, 1)), TxStatus::kOk);
  EXPECT_EQ(b.split.rt_link_state(), LinkState::kBusOff);
  EXPECT_EQ(b.split.rx_link_state(), LinkState::kOk);
  EXPECT_EQ(b.split.tx_counters().bus_off, 1u);
  EXPECT_EQ(b.split.counters().error_frames, 1u);
  // An error frame on the rx bus is the rx side's.
  ASSERT_EQ(b.rx_peer->rt_send(bus_off_frame()), TxStatus::kOk);
  CanFrame f;
  EXPECT_EQ(b.split.rt_receive(f, 0), RxStatus::kTimeout);  // counted, never returned
  EXPECT_EQ(b.split.rx_link_state(), LinkState::kBusOff);
  EXPECT_EQ(b.split.counters().bus_off, 2u);
  // A foreign data frame with our own tx identifier on the tx bus is drained and dropped.
  ASSERT_EQ(b.tx_peer->rt_send(data_frame(kTxId, 9)), TxStatus::kOk);
  ASSERT_EQ(b.split.rt_send(data_frame(kTxId, 2)), TxStatus::kOk);
  EXPECT_EQ(b.split.tx_side_frames_dropped(), 1u);
  EXPECT_EQ(b.split.rt_receive(f, 0), RxStatus::kTimeout);  // it never reaches the receiver
}

TEST(SplitTransport, SendAndReceiveFailuresAreEachSidesOwn) {
  TwoBuses b;
  VirtualBus::inject_send_failure(b.split.tx(), TxStatus::kNetDown);
  EXPECT_EQ(b.split.rt_send(data_frame(kTxId, 1)), TxStatus::kNetDown);
  VirtualBus::inject_send_failure(b.split.tx(), TxStatus::kOk);
  VirtualBus::inject_receive_failure(b.split.rx(), RxStatus::kNoDevice);
  CanFrame f;
  EXPECT_EQ(b.split.rt_receive(f, 0), RxStatus::kNoDevice);
  EXPECT_EQ(b.split.rt_send(data_frame(kTxId, 2)), TxStatus::kOk);  // tx unaffected
  EXPECT_EQ(b.split.tx_counters().tx_errors, 1u);
  EXPECT_EQ(b.split.rx_counters().rx_errors, 1u);
  EXPECT_THROW(SplitTransport(nullptr, b.rx_bus.open_endpoint({})), std::invalid_argument);
}

TEST(SplitTransport, RtCallsDoNotAllocate) {
  TwoBuses b;
  CanFrame f;
  ASSERT_EQ(b.rx_peer->rt_send(data_frame(kRxId, 1)), TxStatus::kOk);
  ASSERT_EQ(b.tx_peer->rt_send(bus_off_frame()), TxStatus::kOk);
  const CanFrame out = data_frame(kTxId, 1);
  test_support::AllocGuard guard;
  const TxStatus sent = b.split.rt_send(out);
  const RxStatus got = b.split.rt_receive(f, 0);
  const RxStatus waited = b.split.rt_receive(f, 1000);
  const LinkState link = b.split.rt_link_state();
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u);
  EXPECT_EQ(sent, TxStatus::kOk);
  EXPECT_EQ(got, RxStatus::kFrame);
  EXPECT_EQ(waited, RxStatus::kTimeout);
  EXPECT_EQ(link, LinkState::kBusOff);
}

// The daemon over two buses, in lockstep: exactly what one bus (and `stagectl sim`) gives,
// every actuator frame on the actuator bus, every encoder frame on the encoder bus.
TEST(SplitTransport, DaemonOverTwoVirtualBusesReproducesTheSimulator) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  o.config.can.tx_interface = "virtual1";  // the encoder frames stay on can.interface's bus
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  EXPECT_EQ(d.stop_reason, "profile_done");
  EXPECT_EQ(d.safety_trips, 0u);
  SimOptions so;
  so.tail = o.tail_s;
  const SimResult sim = simulate(o.config, *o.plant, *o.profile, so);
  EXPECT_EQ(static_cast<double>(d.learning.samples), sim.samples);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_NEAR(d.theta[i], sim.theta_final[i], 1e-9 * std::fabs(sim.theta_final[i]) + 1e-300)
        << kBasisNames[i];
  }
  EXPECT_NEAR(d.metrics.last10.rms, sim.metrics.last10.rms, 1e-10);

  ASSERT_TRUE(d.transport_tx.has_value());
  ASSERT_TRUE(d.transport_rx.has_value());
  EXPECT_GE(d.transport_tx->counters.tx_frames, d.loop.closed_cycles);
  EXPECT_EQ(d.transport_tx->counters.rx_frames, 0u);
  EXPECT_EQ(d.transport_rx->counters.tx_frames, 0u);
  EXPECT_GE(d.transport_rx->counters.rx_frames, d.loop.closed_cycles);
  EXPECT_EQ(d.transport.tx_frames, d.transport_tx->counters.tx_frames);
  EXPECT_EQ(d.transport.rx_frames, d.transport_rx->counters.rx_frames);
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_EQ(d.transport_tx->interface, "virtual1");
  EXPECT_EQ(d.transport_rx->interface, "virtual");

  const auto j = nlohmann::json::parse(daemon_summary_json(d, o.config));
  EXPECT_EQ(j.at("frames").at("transport_tx").at("tx_frames").get<std::uint64_t>(),
            d.transport_tx->counters.tx_frames);
  EXPECT_EQ(j.at("frames").at("transport_rx").at("rx_frames").get<std::uint64_t>(),
            d.transport_rx->counters.rx_frames);
  EXPECT_EQ(j.at("frames").at("transport_rx").at("link_state"), "ok");
}

TEST(SplitTransport, OneBusDaemonReportsNoSides) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  if (o.profile->random) o.profile->random->count = 2;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  EXPECT_FALSE(d.transport_tx.has_value());
  const auto j = nlohmann::json::parse(daemon_summary_json(d, o.config));
  EXPECT_FALSE(j.at("frames").contains("transport_tx"));
  EXPECT_EQ(j.at("tx_interface"), "virtual");
}

TEST(SplitTransport, DaemonRefusesMixingTheVirtualBusWithARealInterface) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.can.rx_interface = "vcan0";
  try {
    Daemon daemon(o);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("can.rx_interface"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stagectl
