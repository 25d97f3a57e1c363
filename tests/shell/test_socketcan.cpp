// SocketCanTransport on a real vcan0 (CAN FD, MTU 72). On a kernel without CAN these tests
// skip; under tools/uml-run (tests/vcan: ctest -L vcan) STAGECTL_REQUIRE_VCAN=1 turns a skip
// into a failure, so the vcan job cannot pass vacuously. The link-state machine (error frames
// and errno → LinkState) is pure and tested everywhere.

#include <gtest/gtest.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>

#include "stagectl/can/linux/socketcan.hpp"
#include "stagectl/protocol/codec.hpp"

namespace stagectl {
namespace {

constexpr const char* kInterface = "vcan0";

std::int64_t mono_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

bool vcan_required() {
  const char* v = std::getenv("STAGECTL_REQUIRE_VCAN");
  return v != nullptr && std::strcmp(v, "1") == 0;
}

// Empty when vcan0 is usable, else the reason.
std::string vcan_unavailable_reason() {
  std::string reason;
  if (!SocketCanTransport::kernel_supports_can(&reason)) return reason;
  if (!SocketCanTransport::interface_usable(kInterface, true, &reason)) return reason;
  return {};
}

#define REQUIRE_VCAN()                                                              \
  do {                                                                              \
    const std::string reason_ = vcan_unavailable_reason();                          \
    if (!reason_.empty()) {                                                         \
      if (vcan_required()) FAIL() << "STAGECTL_REQUIRE_VCAN=1 but " << reason_;     \
      GTEST_SKIP() << "no usable vcan0 (" << reason_ << "); run: tools/uml-run -- " \
                   << "<this test binary>";                                         \
    }                                                                               \
  } while (0)

SocketCanOptions options(std::vector<std::uint32_t> ids, bool fd = true) {
  SocketCanOptions o;
  o.interface = kInterface;
  o.fd = fd;
  o.receive_ids = std::move(ids);
  return o;
}

// Receive with a generous timeout: vcan delivers synchronously, but UML is slow.
constexpr std::int64_t kWait = 1000000000;

// An error frame as the kernel builds it (can_change_state, can_bus_off, can_restart).
CanErrorInfo error_frame(std::uint32_t classes, std::uint8_t controller = 0) {
  CanFrame f;
  f.error = true;
  f.length = 8;
  f.id = classes;
  f.data[1] = controller;
  return decode_error_frame(f);
}

constexpr LinkState kAllStates[] = {LinkState::kOk, LinkState::kErrorPassive, LinkState::kBusOff,
                                    LinkState::kNetDown, LinkState::kNoDevice};

TEST(LinkState, NamesAreTheDocumentedOnes) {
  EXPECT_EQ(link_state_name(LinkState::kOk), "ok");
  EXPECT_EQ(link_state_name(LinkState::kErrorPassive), "error_passive");
  EXPECT_EQ(link_state_name(LinkState::kBusOff), "bus_off");
  EXPECT_EQ(link_state_name(LinkState::kNetDown), "net_down");
  EXPECT_EQ(link_state_name(LinkState::kNoDevice), "no_device");
}

// The sequence a controller goes through on a bus with a broken terminator: warning, passive,
// bus-off, restart (restart-ms), and back to active as the counters fall.
TEST(LinkState, ErrorFramesWalkThroughTheControllerStates) {
  LinkState s = LinkState::kOk;
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kTxWarning));
  EXPECT_EQ(s, LinkState::kOk);  // warning is still error-active
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kTxPassive));
  EXPECT_EQ(s, LinkState::kErrorPassive);
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kRxPassive));
  EXPECT_EQ(s, LinkState::kErrorPassive);
  // Protocol errors and lost arbitration say nothing about the state.
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kProtocol | CanErrorClass::kBusError));
  EXPECT_EQ(s, LinkState::kErrorPassive);
  s = link_state_after_error_frame(s, error_frame(CanErrorClass::kBusOff));
  EXPECT_EQ(s, LinkState::kBusOff);
  // A warning or passive report does not end a bus-off: only a restart or error-active does.
  s = link_state_after_error_frame(s, error_frame(CanErrorClass::kNoAck));
  EXPECT_EQ(s, LinkState::kBusOff);
  s = link_state_after_error_frame(s, error_frame(CanErrorClass::kRestarted));
  EXPECT_EQ(s, LinkState::kOk);
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kRxPassive));
  EXPECT_EQ(s, LinkState::kErrorPassive);
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kRxWarning));
  EXPECT_EQ(s, LinkState::kOk);  // the state decreased to warning: below passive again
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kTxPassive));
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kActive));
  EXPECT_EQ(s, LinkState::kOk);
  // Bus-off wins within one frame; a controller that recovers on its own (hardware
  // auto-recovery) reports error-active, which ends the bus-off too.
  s = link_state_after_error_frame(LinkState::kOk,
                                   error_frame(CanErrorClass::kBusOff | CanErrorClass::kController,
                                               CanControllerStatus::kTxPassive));
  EXPECT_EQ(s, LinkState::kBusOff);
  s = link_state_after_error_frame(
      s, error_frame(CanErrorClass::kController, CanControllerStatus::kActive));
  EXPECT_EQ(s, LinkState::kOk);
  // A restart that finds the counters already passive.
  EXPECT_EQ(
      link_state_after_error_frame(
          LinkState::kBusOff, error_frame(CanErrorClass::kRestarted | CanErrorClass::kController,
                                          CanControllerStatus::kTxPassive)),
      LinkState::kErrorPassive);
  // Overflows are controller problems, not state changes.
  EXPECT_EQ(link_state_after_error_frame(
                LinkState::kErrorPassive,
                error_frame(CanErrorClass::kController, CanControllerStatus::kRxOverflow)),
            LinkState::kErrorPassive);
  // A data frame is not an error frame.
  EXPECT_EQ(link_state_after_error_frame(LinkState::kBusOff, decode_error_frame(CanFrame{})),
            LinkState::kBusOff);
}

TEST(LinkState, ErrnoDownAndGone) {
  for (LinkState s : kAllStates) {
    const bool gone = s == LinkState::kNoDevice;
    EXPECT_EQ(link_state_after_errno(s, ENETDOWN), gone ? s : LinkState::kNetDown);
    EXPECT_EQ(link_state_after_errno(s, ENODEV), LinkState::kNoDevice);
    EXPECT_EQ(link_state_after_errno(s, ENXIO), LinkState::kNoDevice);
    EXPECT_EQ(link_state_after_errno(s, EINVAL), s);  // not a link fact
    // Error frames cannot revive a vanished device either.
    EXPECT_EQ(
        link_state_after_error_frame(LinkState::kNoDevice, error_frame(CanErrorClass::kRestarted)),
        LinkState::kNoDevice);
  }
  // A send or receive that works clears net-down only; the controller states clear through
  // error frames, the missing device never.
  EXPECT_EQ(link_state_after_success(LinkState::kNetDown), LinkState::kOk);
  EXPECT_EQ(link_state_after_success(LinkState::kBusOff), LinkState::kBusOff);
  EXPECT_EQ(link_state_after_success(LinkState::kErrorPassive), LinkState::kErrorPassive);
  EXPECT_EQ(link_state_after_success(LinkState::kNoDevice), LinkState::kNoDevice);
  EXPECT_EQ(link_state_after_success(LinkState::kOk), LinkState::kOk);
  // An error frame proves the interface is up.
  EXPECT_EQ(link_state_after_error_frame(
                LinkState::kNetDown,
                error_frame(CanErrorClass::kController, CanControllerStatus::kTxWarning)),
            LinkState::kOk);
}

TEST(LinkState, ErrnoToStatus) {
  EXPECT_EQ(tx_status_for_errno(EAGAIN), TxStatus::kQueueFull);
  EXPECT_EQ(tx_status_for_errno(ENOBUFS), TxStatus::kQueueFull);
  EXPECT_EQ(tx_status_for_errno(ENETDOWN), TxStatus::kNetDown);
  EXPECT_EQ(tx_status_for_errno(ENODEV), TxStatus::kNoDevice);
  EXPECT_EQ(tx_status_for_errno(ENXIO), TxStatus::kNoDevice);
  EXPECT_EQ(tx_status_for_errno(EINVAL), TxStatus::kError);
  EXPECT_EQ(rx_status_for_errno(EAGAIN), RxStatus::kTimeout);
  EXPECT_EQ(rx_status_for_errno(EINTR), RxStatus::kTimeout);
  EXPECT_EQ(rx_status_for_errno(ENETDOWN), RxStatus::kNetDown);
  EXPECT_EQ(rx_status_for_errno(ENODEV), RxStatus::kNoDevice);
  EXPECT_EQ(rx_status_for_errno(EBADF), RxStatus::kError);
}

// The kernel filter must let through every class the state machine reads, and not the
// per-bit floods.
TEST(LinkState, ErrorFilterHasTheStateClasses) {
  for (std::uint32_t c :
       {CanErrorClass::kController, CanErrorClass::kBusOff, CanErrorClass::kRestarted}) {
    EXPECT_NE(kSocketCanErrorClasses & c, 0u) << c;
  }
  for (std::uint32_t c :
       {CanErrorClass::kProtocol, CanErrorClass::kBusError, CanErrorClass::kLostArbitration}) {
    EXPECT_EQ(kSocketCanErrorClasses & c, 0u) << c;
  }
}

TEST(SocketCan, ConstructionErrorsSayWhatToDo) {
  std::string reason;
  if (!SocketCanTransport::kernel_supports_can(&reason)) {
    // This machine has no CAN: the error must point at the harness and the virtual bus.
    EXPECT_NE(reason.find("uml-run"), std::string::npos) << reason;
    try {
      SocketCanTransport t(options({}));
      FAIL() << "construction should throw without CAN";
    } catch (const std::runtime_error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("socket(PF_CAN"), std::string::npos) << what;
      EXPECT_NE(what.find("can.interface: virtual"), std::string::npos) << what;
    }
    if (vcan_required()) FAIL() << "STAGECTL_REQUIRE_VCAN=1 but " << reason;
    return;
  }
  try {
    SocketCanOptions o = options({});
    o.interface = "nosuchcan7";
    SocketCanTransport t(o);
    FAIL() << "construction should throw for a missing interface";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("nosuchcan7"), std::string::npos) << what;
    EXPECT_NE(what.find("ip link add"), std::string::npos) << what;
  }
  SocketCanOptions o = options({});
  o.interface = std::string(40, 'x');
  EXPECT_THROW(SocketCanTransport{o}, std::runtime_error);
}

TEST(SocketCan, FdRoundTripWithTimestamp) {
  REQUIRE_VCAN();
  SocketCanTransport ctl(options({encoder_id(1)}));
  SocketCanTransport drive(options({actuator_id(1)}));
  EXPECT_GT(drive.send_buffer_bytes(), 0);
  EXPECT_EQ(drive.limits().send_buffer_bytes, drive.send_buffer_bytes());
  EXPECT_EQ(drive.rt_link_state(), LinkState::kOk);
  std::printf("SO_SNDBUF granted: %d bytes, %s txqueuelen %d\n", drive.send_buffer_bytes(),
              kInterface, drive.tx_queue_length());

  const CanFrame sent = encode_encoder({-1, 0x42, EncoderStatus::kDriveEnabled}, 1, true);
  const std::int64_t before = mono_ns();
  ASSERT_EQ(drive.rt_send(sent), TxStatus::kOk);
  CanFrame got;
  std::int64_t stamp = 0;
  ASSERT_EQ(ctl.rt_receive(got, kWait, &stamp), RxStatus::kFrame);
  const std::int64_t after = mono_ns();
  EXPECT_EQ(got.id, 0x181u);
  EXPECT_TRUE(got.fd);
  EXPECT_TRUE(got.bit_rate_switch);
  EXPECT_FALSE(got.extended || got.remote || got.error);
  ASSERT_EQ(got.length, 8);
  EXPECT_EQ(std::memcmp(got.data, sent.data, 8), 0);
  // The kernel RX stamp, shifted onto CLOCK_MONOTONIC, lies between send and receive (1 ms
  // slack for the realtime→monotonic offset being read at a slightly different instant).
  EXPECT_GE(stamp, before - 1000000);
  EXPECT_LE(stamp, after + 1000000);

  EncoderMessage m;
  ASSERT_EQ(decode_encoder(got, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.position_counts, -1);
  EXPECT_EQ(m.sequence, 0x42);

  // And back the other way.
  ASSERT_EQ(ctl.rt_send(encode_actuator({-123456, 0x42, true}, 1, true)), TxStatus::kOk);
  ASSERT_EQ(drive.rt_receive(got, kWait), RxStatus::kFrame);
  ActuatorMessage a;
  ASSERT_EQ(decode_actuator(got, 1, a), DecodeStatus::kOk);
  EXPECT_EQ(a.force_counts, -123456);
  EXPECT_TRUE(a.enable);

  EXPECT_EQ(ctl.counters().rx_frames, 1u);
  EXPECT_EQ(ctl.counters().tx_frames, 1u);
  EXPECT_EQ(drive.counters().rx_frames, 1u);
  EXPECT_EQ(drive.counters().tx_frames, 1u);
  // The sender does not hear itself.
  EXPECT_EQ(ctl.rt_receive(got, 0), RxStatus::kTimeout);
  EXPECT_EQ(drive.rt_receive(got, 0), RxStatus::kTimeout);
}

TEST(SocketCan, KernelFilterPassesOnlyOurIds) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  SocketCanTransport rx(options({encoder_id(1)}));
  SocketCanTransport all(options({}));  // no filter: hears everything

  CanFrame other;
  other.id = 0x123;
  other.length = 8;
  other.fd = true;
  ASSERT_EQ(tx.rt_send(other), TxStatus::kOk);
  ASSERT_EQ(tx.rt_send(encode_encoder({7, 1, 0}, 2, true)), TxStatus::kOk);  // 0x182
  ASSERT_EQ(tx.rt_send(encode_actuator({7, 1, true}, 1, true)), TxStatus::kOk);
  // An extended frame carrying our identifier passes, so it can be counted as wrong flags.
  CanFrame ext = encode_encoder({8, 2, 0}, 1, false);
  ext.extended = true;
  ASSERT_EQ(tx.rt_send(ext), TxStatus::kOk);
  ASSERT_EQ(tx.rt_send(encode_encoder({9, 3, 0}, 1, true)), TxStatus::kOk);

  EncoderFrameClassifier classifier(1);
  CanFrame f;
  EncoderMessage m;
  ASSERT_EQ(rx.rt_receive(f, kWait), RxStatus::kFrame);
  EXPECT_TRUE(f.extended);
  EXPECT_EQ(classifier.rt_classify(f, m), FrameKind::kWrongFlags);
  ASSERT_EQ(rx.rt_receive(f, kWait), RxStatus::kFrame);
  EXPECT_EQ(classifier.rt_classify(f, m), FrameKind::kOk);
  EXPECT_EQ(m.position_counts, 9);
  EXPECT_EQ(rx.rt_receive(f, 20000000), RxStatus::kTimeout);  // nothing else got through

  int heard = 0;
  while (all.rt_receive(f, 0) == RxStatus::kFrame) ++heard;
  EXPECT_EQ(heard, 5);
}

TEST(SocketCan, ClassicMode) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}, false));
  SocketCanTransport rx_classic(options({encoder_id(3)}, false));
  SocketCanTransport rx_fd(options({encoder_id(3)}, true));
  EXPECT_FALSE(tx.fd_mode());

  ASSERT_EQ(tx.rt_send(encode_encoder({0x00123456789A, 9, 0}, 3, false)), TxStatus::kOk);
  // An FD-flagged 8-byte frame on a classic socket goes out as classic.
  ASSERT_EQ(tx.rt_send(encode_encoder({5, 10, 0}, 3, true)), TxStatus::kOk);
  CanFrame big;
  big.id = encoder_id(3);
  big.length = 12;
  big.fd = true;
  EXPECT_EQ(tx.rt_send(big), TxStatus::kError);  // cannot be classic
  EXPECT_EQ(tx.counters().tx_errors, 1u);

  for (SocketCanTransport* rx : {&rx_classic, &rx_fd}) {
    CanFrame f;
    EncoderMessage m;
    ASSERT_EQ(rx->rt_receive(f, kWait), RxStatus::kFrame);
    EXPECT_FALSE(f.fd);
    EXPECT_FALSE(f.bit_rate_switch);
    ASSERT_EQ(decode_encoder(f, 3, m), DecodeStatus::kOk);
    EXPECT_EQ(m.position_counts, 0x00123456789A);
    ASSERT_EQ(rx->rt_receive(f, kWait), RxStatus::kFrame);
    EXPECT_FALSE(f.fd);
    ASSERT_EQ(decode_encoder(f, 3, m), DecodeStatus::kOk);
    EXPECT_EQ(m.sequence, 10);
  }
  // An FD frame does not reach a classic socket (the kernel drops it for non-FD sockets).
  SocketCanTransport fd_tx(options({0x7ff}, true));
  ASSERT_EQ(fd_tx.rt_send(encode_encoder({6, 11, 0}, 3, true)), TxStatus::kOk);
  CanFrame f;
  EXPECT_EQ(rx_classic.rt_receive(f, 20000000), RxStatus::kTimeout);
  ASSERT_EQ(rx_fd.rt_receive(f, kWait), RxStatus::kFrame);
  EXPECT_TRUE(f.fd);
}

TEST(SocketCan, ReceiveTimeout) {
  REQUIRE_VCAN();
  SocketCanTransport rx(options({encoder_id(9)}));
  CanFrame f;
  const std::int64_t t0 = mono_ns();
  EXPECT_EQ(rx.rt_receive(f, 0), RxStatus::kTimeout);
  const std::int64_t t1 = mono_ns();
  EXPECT_EQ(rx.rt_receive(f, 30000000), RxStatus::kTimeout);
  const std::int64_t t2 = mono_ns();
  EXPECT_LT(t1 - t0, 10000000);
  EXPECT_GE(t2 - t1, 30000000);
  EXPECT_LT(t2 - t1, 500000000);
}

// An error frame in the middle of a wait is counted and the wait goes on to its original end:
// the time left carries over (it does not start again, and the wait does not end early).
TEST(SocketCan, AnErrorFrameDuringAWaitKeepsItsDeadline) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  SocketCanTransport rx(options({encoder_id(9)}));
  // Long enough that User-Mode Linux on a loaded host (its timers late by milliseconds, a
  // thread descheduled for tens) stays well inside the margins below.
  constexpr std::int64_t kTimeout = 1'000'000'000;
  constexpr std::int64_t kErrorAt = 500'000'000;
  std::thread sender([&] {
    std::this_thread::sleep_for(std::chrono::nanoseconds(kErrorAt));
    CanFrame restarted;
    restarted.error = true;
    restarted.length = 8;
    restarted.id = CanErrorClass::kRestarted;
    EXPECT_EQ(tx.rt_send(restarted), TxStatus::kOk);
  });
  CanFrame f;
  const std::int64_t t0 = mono_ns();
  EXPECT_EQ(rx.rt_receive(f, kTimeout), RxStatus::kTimeout);
  const std::int64_t waited = mono_ns() - t0;
  sender.join();
  EXPECT_EQ(rx.counters().restarts, 1u);  // read during the wait, not returned
  EXPECT_GE(waited, kTimeout);
  // A wait that started over at the error frame would take kErrorAt + kTimeout.
  EXPECT_LT(waited, kTimeout + kErrorAt * 3 / 4);
}

// The RX stamps stay on CLOCK_MONOTONIC over many frames: the realtime→monotonic offset is
// cached and read again every 10 ms of stamps (the loop spans several refreshes).
TEST(SocketCan, TimestampsStayMonotonicAcrossOffsetRefreshes) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  SocketCanTransport rx(options({encoder_id(1)}));
  std::int64_t last = 0;
  for (int i = 0; i < 40; ++i) {
    const std::int64_t before = mono_ns();
    ASSERT_EQ(tx.rt_send(encode_encoder({i, static_cast<std::uint16_t>(i), 0}, 1, true)),
              TxStatus::kOk);
    CanFrame got;
    std::int64_t stamp = 0;
    ASSERT_EQ(rx.rt_receive(got, kWait, &stamp), RxStatus::kFrame);
    const std::int64_t after = mono_ns();
    // 1 ms slack, as in FdRoundTripWithTimestamp, for the offset's reading.
    EXPECT_GE(stamp, before - 1000000) << "frame " << i;
    EXPECT_LE(stamp, after + 1000000) << "frame " << i;
    EXPECT_GE(stamp, last - 1000000) << "frame " << i;
    last = stamp;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

TEST(SocketCan, InvalidFramesAreErrorsNotCrashes) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  CanFrame f = encode_encoder({1, 1, 0}, 1, true);
  f.length = 9;  // not a CAN FD length (a controller would pad it to 12): refused
  EXPECT_EQ(tx.rt_send(f), TxStatus::kError);
  f.length = 65;
  EXPECT_EQ(tx.rt_send(f), TxStatus::kError);
  f = encode_encoder({1, 1, 0}, 1, true);
  f.remote = true;  // no remote frames in CAN FD
  EXPECT_EQ(tx.rt_send(f), TxStatus::kError);
  EXPECT_EQ(tx.counters().tx_errors, 3u);
  EXPECT_EQ(tx.counters().tx_frames, 0u);
}

// A reader that falls behind: the kernel drops what its receive buffer cannot hold, and the
// drop count (SO_RXQ_OVFL) arrives with the next frame queued after the drops.
TEST(SocketCan, ReceiveOverflowIsCounted) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  SocketCanOptions o = options({encoder_id(1)});
  o.receive_buffer_bytes = 1;  // clamped to the kernel minimum: a handful of frames
  SocketCanTransport rx(o);

  constexpr int kFlood = 2000;
  int sent = 0;
  for (int i = 0; i < kFlood; ++i) {
    if (tx.rt_send(encode_encoder({i, static_cast<std::uint8_t>(i), 0}, 1, true)) ==
        TxStatus::kOk) {
      ++sent;
    }
  }
  const TransportCounters txc = tx.counters();
  EXPECT_EQ(txc.tx_frames + txc.tx_queue_full, static_cast<std::uint64_t>(kFlood));
  CanFrame f;
  int received = 0;
  while (rx.rt_receive(f, 0) == RxStatus::kFrame) ++received;
  EXPECT_GT(received, 0);
  EXPECT_LT(received, sent);
  // One more frame carries the cumulative drop count.
  ASSERT_EQ(tx.rt_send(encode_encoder({-1, 0, 0}, 1, true)), TxStatus::kOk);
  ASSERT_EQ(rx.rt_receive(f, kWait), RxStatus::kFrame);
  ++received;
  EXPECT_EQ(rx.counters().rx_dropped + static_cast<std::uint64_t>(received),
            static_cast<std::uint64_t>(sent + 1));
  std::printf("rx overflow: sent %d, received %d, kernel dropped %llu\n", sent + 1, received,
              static_cast<unsigned long long>(rx.counters().rx_dropped));
}

// A burst of sends never blocks; each attempt is either sent or counted as queue-full.
TEST(SocketCan, SendNeverBlocks) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  constexpr int kBurst = 5000;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < kBurst; ++i) tx.rt_send(encode_actuator({i, 0, true}, 1, true));
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const TransportCounters c = tx.counters();
  EXPECT_EQ(c.tx_frames + c.tx_queue_full, static_cast<std::uint64_t>(kBurst));
  EXPECT_EQ(c.tx_errors, 0u);
  EXPECT_LT(s, 10.0);
  std::printf("send burst: %d frames in %.3f s, %llu queue-full\n", kBurst, s,
              static_cast<unsigned long long>(c.tx_queue_full));
}

// Error frames cannot come from a vcan "controller", but a raw socket may write one (CAN_ERR_FLAG
// set) and vcan loops it back to the other sockets, whose CAN_RAW_ERR_FILTER lets it in. The
// receiver must decode and count it, and never return it as a data frame.
TEST(SocketCan, ErrorFramesAreCountedNotReturned) {
  REQUIRE_VCAN();
  SocketCanTransport tx(options({0x7ff}));
  SocketCanTransport rx(options({encoder_id(1)}));
  SocketCanOptions no_err = options({encoder_id(1)});
  no_err.error_frames = false;
  SocketCanTransport rx_no_err(no_err);
  CanFrame err;
  err.error = true;
  err.length = 8;
  err.id = CanErrorClass::kBusOff | CanErrorClass::kController;
  err.data[1] = CanControllerStatus::kTxPassive;
  EXPECT_EQ(rx.rt_link_state(), LinkState::kOk);
  ASSERT_EQ(tx.rt_send(err), TxStatus::kOk);
  ASSERT_EQ(tx.rt_send(encode_encoder({1, 1, 0}, 1, true)), TxStatus::kOk);
  for (SocketCanTransport* r : {&rx, &rx_no_err}) {
    CanFrame f;
    ASSERT_EQ(r->rt_receive(f, kWait), RxStatus::kFrame);
    EXPECT_FALSE(f.error);
    EXPECT_EQ(f.id, encoder_id(1));
    EXPECT_EQ(r->rt_receive(f, 0), RxStatus::kTimeout);
  }
  const TransportCounters c = rx.counters();
  EXPECT_EQ(c.error_frames, 1u);
  EXPECT_EQ(c.bus_off, 1u);
  EXPECT_EQ(c.error_passive, 1u);
  EXPECT_EQ(c.controller_problems, 1u);
  EXPECT_EQ(c.rx_frames, 1u);
  EXPECT_EQ(rx.rt_link_state(), LinkState::kBusOff);
  EXPECT_EQ(c.link_changes, 1u);
  EXPECT_EQ(rx_no_err.counters().error_frames, 0u);  // filtered out in the kernel
  EXPECT_EQ(rx_no_err.rt_link_state(), LinkState::kOk);
  // The restart the kernel reports after restart-ms.
  CanFrame restarted;
  restarted.error = true;
  restarted.length = 8;
  restarted.id = CanErrorClass::kRestarted;
  ASSERT_EQ(tx.rt_send(restarted), TxStatus::kOk);
  CanFrame f;
  EXPECT_EQ(rx.rt_receive(f, kWait / 10), RxStatus::kTimeout);  // counted, not returned
  EXPECT_EQ(rx.rt_link_state(), LinkState::kOk);
  EXPECT_EQ(rx.counters().restarts, 1u);
}

// Lockstep as the emulator runs it (main thread = drive): encoder k out, actuator k back from
// the controller thread, over two sockets. Reports the round-trip rate (the issue's "lockstep
// frames per second" figure).
TEST(SocketCan, LockstepPingPong) {
  REQUIRE_VCAN();
  constexpr int kRounds = 3000;  // UML: ~1000 round trips/s on a loaded 2-core host
  SocketCanTransport drive(options({actuator_id(1)}));
  SocketCanTransport controller(options({encoder_id(1)}));
  std::atomic<int> controller_bad{0};
  std::thread controller_thread([&] {
    CanFrame f;
    EncoderMessage m;
    for (int k = 0; k < kRounds; ++k) {
      if (controller.rt_receive(f, kWait) != RxStatus::kFrame ||
          decode_encoder(f, 1, m) != DecodeStatus::kOk || m.position_counts != k) {
        controller_bad.fetch_add(1);
        return;
      }
      while (controller.rt_send(encode_actuator({-k, m.sequence, true}, 1, true)) ==
             TxStatus::kQueueFull) {
      }
    }
  });
  int bad = 0;
  CanFrame f;
  ActuatorMessage a;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < kRounds && bad == 0; ++k) {
    while (drive.rt_send(encode_encoder({k, static_cast<std::uint8_t>(k), 0}, 1, true)) ==
           TxStatus::kQueueFull) {
    }
    if (drive.rt_receive(f, kWait) != RxStatus::kFrame ||
        decode_actuator(f, 1, a) != DecodeStatus::kOk || a.force_counts != -k ||
        a.sequence != static_cast<std::uint8_t>(k)) {
      ++bad;
    }
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  controller_thread.join();
  EXPECT_EQ(bad, 0);
  EXPECT_EQ(controller_bad.load(), 0);
  EXPECT_EQ(drive.counters().rx_dropped + controller.counters().rx_dropped, 0u);
  RecordProperty("round_trips_per_second", static_cast<int>(kRounds / s));
  std::printf("vcan lockstep: %d round trips in %.3f s = %.0f round trips/s (%.0f frames/s)\n",
              kRounds, s, kRounds / s, 2 * kRounds / s);
}

}  // namespace
}  // namespace stagectl
