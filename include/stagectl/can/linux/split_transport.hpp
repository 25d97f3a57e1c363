#pragma once
// A CanTransport over two buses: frames go out on one transport (tx) and come in from another
// (rx). The daemon uses it when can.tx_interface and can.rx_interface name different interfaces
// (actuator frames on tx, encoder frames on rx: two buses for what one cannot carry); the
// emulator uses it the other way round.
//
// - rt_send → tx.rt_send; rt_receive → rx.rt_receive. Nothing crosses between the two: a frame
//   sent never shows up on the rx side (unless the buses are wired together outside).
// - The tx bus's error frames (bus-off, error-passive of the sending controller) arrive on the
//   tx transport's receive side, which nobody else reads: after each send, rt_send drains it
//   without waiting (at most kTxDrainFrames frames, each a non-blocking receive: one extra
//   recvmsg per cycle on SocketCAN), so the tx transport's link state follows its bus. Data
//   frames found there are dropped (open the tx transport with a receive filter that matches
//   nothing the controller should act on: the daemon passes its own actuator identifier, which
//   a raw socket never receives back from itself).
// - rt_link_state(): the worse of the two (worse_link_state): the loop cannot close through a
//   link that is sick on either side.
// - counters(): the sum of the two, field by field (tx_frames come from tx, rx_frames from rx,
//   error frames from both); tx_counters() / rx_counters() give each side alone. limits(): the
//   tx side's (the TX queue is there).
//
// Thread contract: as CanTransport. rt_* never allocate, lock, throw or log (they only forward
// to the two transports' rt_* calls). One thread uses the instance, and through it both
// transports; counters() from any thread.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>

#include "stagectl/can/transport.hpp"

namespace stagectl {

// How bad a link state is, for combining two: ok < error-passive < net-down < bus-off <
// no-device. Net-down (the interface is down; clears on its own once it is up) ranks below
// bus-off (the controller left the bus; only a restart brings it back); no-device is sticky and
// ends the run, so it wins.
constexpr int link_state_severity(LinkState state) noexcept {
  switch (state) {
    case LinkState::kOk:
      return 0;
    case LinkState::kErrorPassive:
      return 1;
    case LinkState::kNetDown:
      return 2;
    case LinkState::kBusOff:
      return 3;
    case LinkState::kNoDevice:
      return 4;
  }
  return 4;
}

constexpr LinkState worse_link_state(LinkState a, LinkState b) noexcept {
  return link_state_severity(b) > link_state_severity(a) ? b : a;
}

// Field-by-field sum of two counter sets.
TransportCounters add_counters(const TransportCounters& a, const TransportCounters& b) noexcept;

class SplitTransport final : public CanTransport {
 public:
  // Frames received on the tx side that rt_send drains per call (error frames are few: a state
  // change each; more than this many in one cycle wait for the next).
  static constexpr int kTxDrainFrames = 4;

  // Both non-null (std::invalid_argument otherwise).
  SplitTransport(std::unique_ptr<CanTransport> tx, std::unique_ptr<CanTransport> rx);

  TxStatus rt_send(const CanFrame& frame) noexcept override;
  RxStatus rt_receive(CanFrame& frame, std::int64_t timeout_ns,
                      std::int64_t* rx_timestamp_ns = nullptr) noexcept override {
    return rx_->rt_receive(frame, timeout_ns, rx_timestamp_ns);
  }
  LinkState rt_link_state() const noexcept override {
    return worse_link_state(tx_->rt_link_state(), rx_->rt_link_state());
  }
  TransportCounters counters() const override {
    return add_counters(tx_->counters(), rx_->counters());
  }
  TransportLimits limits() const override { return tx_->limits(); }

  TransportCounters tx_counters() const { return tx_->counters(); }
  TransportCounters rx_counters() const { return rx_->counters(); }
  LinkState tx_link_state() const noexcept { return tx_->rt_link_state(); }
  LinkState rx_link_state() const noexcept { return rx_->rt_link_state(); }
  CanTransport& tx() noexcept { return *tx_; }
  CanTransport& rx() noexcept { return *rx_; }
  // Data frames the tx-side drain found and dropped (foreign traffic on the tx bus).
  // Any thread (relaxed atomic).
  std::uint64_t tx_side_frames_dropped() const noexcept {
    return tx_side_dropped_.load(std::memory_order_relaxed);
  }

 private:
  std::unique_ptr<CanTransport> tx_;
  std::unique_ptr<CanTransport> rx_;
  CanFrame drain_frame_{};  // preallocated: rt_send's drain allocates nothing
  std::atomic<std::uint64_t> tx_side_dropped_{0};
};

}  // namespace stagectl
