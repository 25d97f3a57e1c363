#include "stagectl/can/linux/split_transport.hpp"

#include <stdexcept>

namespace stagectl {

TransportCounters add_counters(const TransportCounters& a, const TransportCounters& b) noexcept {
  TransportCounters sum;
#define STAGECTL_X(name, doc) sum.name = a.name + b.name;
  STAGECTL_TRANSPORT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  return sum;
}

SplitTransport::SplitTransport(std::unique_ptr<CanTransport> tx, std::unique_ptr<CanTransport> rx)
    : tx_(std::move(tx)), rx_(std::move(rx)) {
  if (!tx_ || !rx_) throw std::invalid_argument("SplitTransport needs a tx and an rx transport");
}

TxStatus SplitTransport::rt_send(const CanFrame& frame) noexcept {
  const TxStatus status = tx_->rt_send(frame);
  // The tx bus's error frames reach only the tx transport's receive side: read them here so
  // that its link state moves (the transport counts and decodes them and returns data frames
  // only). Non-blocking: timeout 0.
  for (int i = 0; i < kTxDrainFrames; ++i) {
    if (tx_->rt_receive(drain_frame_, 0, nullptr) != RxStatus::kFrame) break;
    tx_side_dropped_.fetch_add(1, std::memory_order_relaxed);
  }
  return status;
}

}  // namespace stagectl
