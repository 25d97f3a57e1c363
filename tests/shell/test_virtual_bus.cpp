// The in-process virtual CAN bus (stagectl/can/linux/virtual_bus.hpp): delivery rules, filtering,
// overflow counting, timeouts, the link state and its test hooks, and a two-thread ping-pong
// like the daemon loop and the embedded emulator. Run under -DSTAGECTL_SANITIZE=thread to check
// the lock-free design.

#include <gtest/gtest.h>
#include <time.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/protocol/codec.hpp"

namespace stagectl {
namespace {

std::int64_t mono_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

CanFrame data_frame(std::uint32_t id, std::uint8_t tag) {
  CanFrame f;
  f.id = id;
  f.length = 8;
  f.data[0] = tag;
  return f;
}

TEST(VirtualBus, DeliversToOthersNotToSenderInOrder) {
  VirtualBus bus;
  auto a = bus.open_endpoint({});
  auto b = bus.open_endpoint({});
  auto c = bus.open_endpoint({});
  EXPECT_EQ(bus.open_endpoints(), 3u);
  for (int i = 0; i < 100; ++i) {
    ASSERT_EQ(a->rt_send(data_frame(0x181, static_cast<std::uint8_t>(i))), TxStatus::kOk);
  }
  CanFrame f;
  std::int64_t stamp = 0;
  for (auto* rx : {b.get(), c.get()}) {
    for (int i = 0; i < 100; ++i) {
      ASSERT_EQ(rx->rt_receive(f, 0, &stamp), RxStatus::kFrame);
      EXPECT_EQ(f.data[0], static_cast<std::uint8_t>(i));  // FIFO per sender
      EXPECT_EQ(f.id, 0x181u);
      EXPECT_GT(stamp, 0);
      EXPECT_LE(stamp, mono_ns());
    }
    EXPECT_EQ(rx->rt_receive(f, 0), RxStatus::kTimeout);
  }
  EXPECT_EQ(a->rt_receive(f, 0), RxStatus::kTimeout);  // no loopback to the sender
  EXPECT_EQ(a->counters().tx_frames, 100u);
  EXPECT_EQ(b->counters().rx_frames, 100u);
  EXPECT_EQ(c->counters().rx_frames, 100u);
}

TEST(VirtualBus, FiltersById) {
  VirtualBus bus;
  auto tx = bus.open_endpoint({});
  auto enc_rx = bus.open_endpoint({encoder_id(1)});
  auto act_rx = bus.open_endpoint({actuator_id(1), actuator_id(2)});
  tx->rt_send(encode_encoder({5, 1, 0}, 1, true));
  tx->rt_send(encode_actuator({6, 1, true}, 1, true));
  tx->rt_send(encode_actuator({7, 1, true}, 2, true));
  tx->rt_send(data_frame(0x123, 0));
  tx->rt_send(encode_encoder({8, 1, 0}, 2, true));

  CanFrame f;
  ASSERT_EQ(enc_rx->rt_receive(f, 0), RxStatus::kFrame);
  EncoderMessage em;
  ASSERT_EQ(decode_encoder(f, 1, em), DecodeStatus::kOk);
  EXPECT_EQ(em.position_counts, 5);
  EXPECT_EQ(enc_rx->rt_receive(f, 0), RxStatus::kTimeout);

  ASSERT_EQ(act_rx->rt_receive(f, 0), RxStatus::kFrame);
  EXPECT_EQ(f.id, actuator_id(1));
  ASSERT_EQ(act_rx->rt_receive(f, 0), RxStatus::kFrame);
  EXPECT_EQ(f.id, actuator_id(2));
  EXPECT_EQ(act_rx->rt_receive(f, 0), RxStatus::kTimeout);
}

TEST(VirtualBus, OverflowDropsAndCountsButSendSucceeds) {
  VirtualBus bus;
  auto tx = bus.open_endpoint({});
  auto small = bus.open_endpoint({}, 8);
  auto big = bus.open_endpoint({}, 64);
  for (int i = 0; i < 20; ++i) {
    EXPECT_EQ(tx->rt_send(data_frame(0x100, static_cast<std::uint8_t>(i))), TxStatus::kOk);
  }
  EXPECT_EQ(small->counters().rx_dropped, 12u);
  EXPECT_EQ(big->counters().rx_dropped, 0u);
  CanFrame f;
  for (int i = 0; i < 8; ++i) {
    ASSERT_EQ(small->rt_receive(f, 0), RxStatus::kFrame);
    EXPECT_EQ(f.data[0], i);  // the oldest are kept, the newest dropped (as a socket queue)
  }
  EXPECT_EQ(small->rt_receive(f, 0), RxStatus::kTimeout);
  // Space is reusable after draining.
  tx->rt_send(data_frame(0x100, 99));
  ASSERT_EQ(small->rt_receive(f, 0), RxStatus::kFrame);
  EXPECT_EQ(f.data[0], 99);
  EXPECT_EQ(small->counters().rx_dropped, 12u);
}

TEST(VirtualBus, TimeoutWaitsAboutTheRequestedTime) {
  VirtualBus bus;
  auto a = bus.open_endpoint({});
  auto b = bus.open_endpoint({});
  CanFrame f;
  const std::int64_t t0 = mono_ns();
  EXPECT_EQ(b->rt_receive(f, 0), RxStatus::kTimeout);
  const std::int64_t t1 = mono_ns();
  EXPECT_LT(t1 - t0, 10000000);  // poll: returns at once (10 ms allows for a preemption)
  EXPECT_EQ(b->rt_receive(f, 20000000), RxStatus::kTimeout);
  const std::int64_t t2 = mono_ns();
  EXPECT_GE(t2 - t1, 20000000);
  EXPECT_LT(t2 - t1, 200000000);  // a loaded 2-core CI machine, still far below 10×

  // A frame sent while the receiver sleeps wakes it well before its 5 s timeout.
  std::atomic<std::int64_t> sent_at{0};
  std::thread sender([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    sent_at.store(mono_ns());
    a->rt_send(data_frame(0x181, 1));
  });
  EXPECT_EQ(b->rt_receive(f, 5000000000), RxStatus::kFrame);
  const std::int64_t t3 = mono_ns();
  sender.join();
  EXPECT_GE(t3, sent_at.load());
  EXPECT_LT(t3 - sent_at.load(), 500000000);
}

TEST(VirtualBus, ErrorFramesAreCountedNotReturned) {
  VirtualBus bus;
  auto a = bus.open_endpoint({});
  auto b = bus.open_endpoint({encoder_id(1)});  // error frames bypass the id filter
  CanFrame err;
  err.error = true;
  err.length = 8;
  err.id = CanErrorClass::kBusOff | CanErrorClass::kController;
  err.data[1] = CanControllerStatus::kRxPassive;
  a->rt_send(err);
  a->rt_send(encode_encoder({1, 1, 0}, 1, true));
  CanFrame f;
  ASSERT_EQ(b->rt_receive(f, 0), RxStatus::kFrame);
  EXPECT_FALSE(f.error);
  const TransportCounters c = b->counters();
  EXPECT_EQ(c.error_frames, 1u);
  EXPECT_EQ(c.bus_off, 1u);
  EXPECT_EQ(c.error_passive, 1u);
  EXPECT_EQ(c.controller_problems, 1u);
  EXPECT_EQ(c.rx_frames, 1u);
  // The receiver's link state follows the error frames, as on SocketCAN; the sender's not.
  EXPECT_EQ(b->rt_link_state(), LinkState::kBusOff);
  EXPECT_EQ(a->rt_link_state(), LinkState::kOk);
  err.id = CanErrorClass::kRestarted;
  a->rt_send(err);
  EXPECT_EQ(b->rt_receive(f, 0), RxStatus::kTimeout);
  EXPECT_EQ(b->rt_link_state(), LinkState::kOk);
  EXPECT_EQ(b->counters().restarts, 1u);
  EXPECT_EQ(b->counters().link_changes, 2u);
}

TEST(VirtualBus, InjectedLinkStateAndFailures) {
  VirtualBus bus;
  auto ctl = bus.open_endpoint({encoder_id(1)});
  auto drive = bus.open_endpoint({actuator_id(1)});
  EXPECT_EQ(ctl->rt_link_state(), LinkState::kOk);
  EXPECT_EQ(ctl->limits().send_buffer_bytes, 0);  // no kernel queue behind a virtual endpoint

  // One endpoint: its state changes, the other's does not.
  ASSERT_TRUE(VirtualBus::inject_link_state(*ctl, LinkState::kBusOff));
  EXPECT_EQ(ctl->rt_link_state(), LinkState::kBusOff);
  EXPECT_EQ(drive->rt_link_state(), LinkState::kOk);
  EXPECT_EQ(ctl->counters().link_changes, 1u);
  // The link state alone does not stop frames; the send failure does, until cleared.
  EXPECT_EQ(ctl->rt_send(encode_actuator({1, 1, true}, 1, true)), TxStatus::kOk);
  ASSERT_TRUE(VirtualBus::inject_send_failure(*ctl, TxStatus::kNetDown));
  EXPECT_EQ(ctl->rt_send(encode_actuator({2, 2, true}, 1, true)), TxStatus::kNetDown);
  ASSERT_TRUE(VirtualBus::inject_send_failure(*ctl, TxStatus::kQueueFull));
  EXPECT_EQ(ctl->rt_send(encode_actuator({3, 3, true}, 1, true)), TxStatus::kQueueFull);
  ASSERT_TRUE(VirtualBus::inject_send_failure(*ctl, TxStatus::kOk));
  EXPECT_EQ(ctl->rt_send(encode_actuator({4, 4, true}, 1, true)), TxStatus::kOk);
  const TransportCounters c = ctl->counters();
  EXPECT_EQ(c.tx_frames, 2u);
  EXPECT_EQ(c.tx_errors, 1u);
  EXPECT_EQ(c.tx_queue_full, 1u);
  // Only the frames that were "sent" arrive: 1 and 4.
  CanFrame f;
  ActuatorMessage m;
  ASSERT_EQ(drive->rt_receive(f, 0), RxStatus::kFrame);
  ASSERT_EQ(decode_actuator(f, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.force_counts, 1);
  ASSERT_EQ(drive->rt_receive(f, 0), RxStatus::kFrame);
  ASSERT_EQ(decode_actuator(f, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.force_counts, 4);
  EXPECT_EQ(drive->rt_receive(f, 0), RxStatus::kTimeout);

  // Receive failures: an error status at once, a timeout after the timeout; frames wait.
  drive->rt_send(encode_encoder({7, 7, 0}, 1, true));
  ASSERT_TRUE(VirtualBus::inject_receive_failure(*ctl, RxStatus::kNoDevice));
  EXPECT_EQ(ctl->rt_receive(f, 0), RxStatus::kNoDevice);
  ASSERT_TRUE(VirtualBus::inject_receive_failure(*ctl, RxStatus::kTimeout));
  const std::int64_t t0 = mono_ns();
  EXPECT_EQ(ctl->rt_receive(f, 5000000), RxStatus::kTimeout);
  EXPECT_GE(mono_ns() - t0, 5000000);
  ASSERT_TRUE(VirtualBus::inject_receive_failure(*ctl, RxStatus::kFrame));
  ASSERT_EQ(ctl->rt_receive(f, 0), RxStatus::kFrame);
  EXPECT_EQ(f.id, encoder_id(1));
  EXPECT_EQ(ctl->counters().rx_errors, 1u);

  // Bus-wide: every endpoint opened so far.
  bus.inject_link_state(LinkState::kNoDevice);
  EXPECT_EQ(ctl->rt_link_state(), LinkState::kNoDevice);
  EXPECT_EQ(drive->rt_link_state(), LinkState::kNoDevice);
  bus.inject_send_failure(TxStatus::kNoDevice);
  EXPECT_EQ(drive->rt_send(encode_encoder({8, 8, 0}, 1, true)), TxStatus::kNoDevice);
  bus.inject_send_failure(TxStatus::kOk);
  bus.inject_link_state(LinkState::kOk);
  EXPECT_EQ(drive->rt_send(encode_encoder({9, 9, 0}, 1, true)), TxStatus::kOk);
  EXPECT_EQ(drive->rt_link_state(), LinkState::kOk);
  auto late = bus.open_endpoint({});
  EXPECT_EQ(late->rt_link_state(), LinkState::kOk);
}

// A transport that is not a virtual endpoint: the static hooks refuse it.
class NotVirtual final : public CanTransport {
 public:
  TxStatus rt_send(const CanFrame&) noexcept override { return TxStatus::kOk; }
  RxStatus rt_receive(CanFrame&, std::int64_t, std::int64_t*) noexcept override {
    return RxStatus::kTimeout;
  }
  LinkState rt_link_state() const noexcept override { return LinkState::kOk; }
  TransportCounters counters() const override { return {}; }
};

TEST(VirtualBus, HooksRefuseOtherTransports) {
  NotVirtual t;
  EXPECT_FALSE(VirtualBus::inject_link_state(t, LinkState::kBusOff));
  EXPECT_FALSE(VirtualBus::inject_send_failure(t, TxStatus::kError));
  EXPECT_FALSE(VirtualBus::inject_receive_failure(t, RxStatus::kError));
}

// The loop thread sends and reads the state while a test thread flips it (TSan: no race).
TEST(VirtualBus, InjectionFromAnotherThread) {
  VirtualBus bus;
  auto ctl = bus.open_endpoint({});
  auto peer = bus.open_endpoint({});
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> seen_bus_off{0};
  std::thread loop([&] {
    while (!done.load(std::memory_order_acquire)) {
      ctl->rt_send(data_frame(0x201, 0));
      if (ctl->rt_link_state() == LinkState::kBusOff) seen_bus_off.fetch_add(1);
    }
  });
  // 200 flips, and on until the loop thread has seen both states (a busy machine may start it
  // late, or deschedule it through the flips), 5 s at most.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  for (int i = 0; i < 200 || ((seen_bus_off.load() == 0 || ctl->counters().tx_errors == 0) &&
                              std::chrono::steady_clock::now() < give_up);
       ++i) {
    bus.inject_link_state(i % 2 == 0 ? LinkState::kBusOff : LinkState::kOk);
    bus.inject_send_failure(i % 2 == 0 ? TxStatus::kError : TxStatus::kOk);
    std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
  done.store(true, std::memory_order_release);
  loop.join();
  EXPECT_GT(seen_bus_off.load(), 0u);
  EXPECT_GT(ctl->counters().tx_errors, 0u);
  EXPECT_GT(ctl->counters().tx_frames, 0u);
}

TEST(VirtualBus, RejectsOversizeFramesAndBadCapacity) {
  VirtualBus bus;
  auto a = bus.open_endpoint({});
  CanFrame f = data_frame(0x181, 0);
  f.length = 12;  // classic frames carry at most 8 bytes
  EXPECT_EQ(a->rt_send(f), TxStatus::kError);
  f.fd = true;
  EXPECT_EQ(a->rt_send(f), TxStatus::kOk);
  f.length = 9;  // not a CAN FD length
  EXPECT_EQ(a->rt_send(f), TxStatus::kError);
  EXPECT_EQ(a->counters().tx_errors, 2u);
  EXPECT_THROW(bus.open_endpoint({}, 1), std::invalid_argument);
}

TEST(VirtualBus, ClosedEndpointNoLongerReceivesAndBusMayDieFirst) {
  std::unique_ptr<CanTransport> a;
  {
    VirtualBus bus;
    a = bus.open_endpoint({});
    auto b = bus.open_endpoint({});
    b.reset();
    EXPECT_EQ(bus.open_endpoints(), 1u);
  }
  // The endpoint shares the bus state: still usable, nobody listens.
  EXPECT_EQ(a->rt_send(data_frame(0x181, 0)), TxStatus::kOk);
}

// Lockstep as between the embedded emulator (the drive) and the daemon loop (the controller):
// the drive sends encoder k, the controller answers actuator k, the drive waits for it before
// sending k+1. Every frame must arrive once, in order, with no drops.
TEST(VirtualBus, TwoThreadPingPong100k) {
  constexpr int kFrames = 100000;
  VirtualBus bus;
  auto drive = bus.open_endpoint({actuator_id(1)}, 16);
  auto controller = bus.open_endpoint({encoder_id(1)}, 16);
  std::atomic<int> controller_errors{0};

  std::thread controller_thread([&] {
    CanFrame f;
    EncoderMessage m;
    for (int k = 0; k < kFrames; ++k) {
      if (controller->rt_receive(f, 2000000000) != RxStatus::kFrame ||
          decode_encoder(f, 1, m) != DecodeStatus::kOk || m.position_counts != k) {
        controller_errors.fetch_add(1);
        return;
      }
      controller->rt_send(encode_actuator({-k, m.sequence, true}, 1, true));
    }
  });

  CanFrame f;
  ActuatorMessage am;
  int bad = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < kFrames && bad == 0; ++k) {
    const auto seq = static_cast<std::uint8_t>(k);
    drive->rt_send(encode_encoder({k, seq, 0}, 1, true));
    if (drive->rt_receive(f, 2000000000) != RxStatus::kFrame ||
        decode_actuator(f, 1, am) != DecodeStatus::kOk || am.sequence != seq ||
        am.force_counts != -k) {
      ++bad;
    }
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  controller_thread.join();
  EXPECT_EQ(bad, 0);
  EXPECT_EQ(controller_errors.load(), 0);
  EXPECT_EQ(drive->counters().rx_frames, static_cast<std::uint64_t>(kFrames));
  EXPECT_EQ(controller->counters().rx_frames, static_cast<std::uint64_t>(kFrames));
  EXPECT_EQ(drive->counters().rx_dropped + controller->counters().rx_dropped, 0u);
  RecordProperty("round_trips_per_second", static_cast<int>(kFrames / seconds));
  std::printf("virtual bus ping-pong: %d round trips in %.3f s (%.0f /s)\n", kFrames, seconds,
              kFrames / seconds);
}

// Several producers into one endpoint (the MPSC path): nothing lost or duplicated, each
// producer's frames stay in order.
TEST(VirtualBus, ManyProducersOneConsumer) {
  constexpr int kProducers = 3;
  constexpr int kPerProducer = 20000;
  VirtualBus bus;
  auto rx = bus.open_endpoint({}, 256);
  std::vector<std::unique_ptr<CanTransport>> tx;
  for (int p = 0; p < kProducers; ++p) tx.push_back(bus.open_endpoint({0x7ff}));  // hear nothing
  std::vector<std::thread> threads;
  std::atomic<bool> go{false};
  for (int p = 0; p < kProducers; ++p) {
    threads.emplace_back([&, p] {
      while (!go.load()) {
      }
      for (int i = 0; i < kPerProducer; ++i) {
        CanFrame f;
        f.id = static_cast<std::uint32_t>(0x100 + p);
        f.length = 8;
        f.data[0] = static_cast<std::uint8_t>(i);
        f.data[1] = static_cast<std::uint8_t>(i >> 8);
        f.data[2] = static_cast<std::uint8_t>(i >> 16);
        tx[static_cast<std::size_t>(p)]->rt_send(f);
      }
    });
  }
  go.store(true);
  std::vector<int> next(kProducers, 0);
  int received = 0;
  int order_errors = 0;
  CanFrame f;
  const std::uint64_t expected = kProducers * kPerProducer;
  while (static_cast<std::uint64_t>(received) + rx->counters().rx_dropped < expected) {
    if (rx->rt_receive(f, 100000000) != RxStatus::kFrame) continue;
    const int p = static_cast<int>(f.id) - 0x100;
    const int i = f.data[0] | (f.data[1] << 8) | (f.data[2] << 16);
    if (i < next[static_cast<std::size_t>(p)]) ++order_errors;
    next[static_cast<std::size_t>(p)] = i + 1;
    ++received;
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(order_errors, 0);
  // Every frame is either received or counted as dropped: none vanishes, none is duplicated.
  EXPECT_EQ(static_cast<std::uint64_t>(received) + rx->counters().rx_dropped, expected);
  EXPECT_EQ(rx->rt_receive(f, 0), RxStatus::kTimeout);
}

}  // namespace
}  // namespace stagectl
