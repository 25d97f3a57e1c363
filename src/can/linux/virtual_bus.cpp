#include "stagectl/can/linux/virtual_bus.hpp"

#include <linux/futex.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <climits>
#include <mutex>
#include <stdexcept>
#include <string>

#include "stagectl/can/linux/socketcan.hpp"

namespace stagectl {

namespace {

std::int64_t monotonic_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// The futex word is a std::atomic<uint32_t>; it is lock-free and has the size and alignment of
// uint32_t, which is what FUTEX_WAIT needs.
static_assert(sizeof(std::atomic<std::uint32_t>) == sizeof(std::uint32_t));
static_assert(std::atomic<std::uint32_t>::is_always_lock_free);

void futex_wait(std::atomic<std::uint32_t>* word, std::uint32_t expected,
                std::int64_t timeout_ns) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(timeout_ns / 1000000000);
  ts.tv_nsec = static_cast<long>(timeout_ns % 1000000000);
  // Relative timeout; EAGAIN (value changed), EINTR and ETIMEDOUT all just return.
  syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(word), FUTEX_WAIT_PRIVATE, expected, &ts,
          nullptr, 0);
}

void sleep_ns(std::int64_t ns) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / 1000000000);
  ts.tv_nsec = static_cast<long>(ns % 1000000000);
  while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
  }
}

void futex_wake_one(std::atomic<std::uint32_t>* word) noexcept {
  syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(word), FUTEX_WAKE_PRIVATE, 1, nullptr,
          nullptr, 0);
}

std::size_t round_up_pow2(std::size_t n) {
  std::size_t p = 2;
  while (p < n) p <<= 1;
  return p;
}

void bump(std::atomic<std::uint64_t>& c) noexcept {
  c.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace

namespace detail {

// One receiving endpoint: a bounded multi-producer single-consumer queue (D. Vyukov's bounded
// MPMC queue with per-cell sequence numbers, used with a single consumer), its filter and its
// counters. Lives as long as the bus state, so senders can touch it after it is closed.
struct VirtualEndpointState {
  struct Cell {
    std::atomic<std::size_t> sequence{0};
    CanFrame frame;
    std::int64_t stamp_ns = 0;
  };

  VirtualEndpointState(const VirtualEndpointOptions& options)
      : ids(options.receive_ids),
        name(options.name),
        cells(round_up_pow2(options.queue_capacity)),
        mask(cells.size() - 1) {
    std::sort(ids.begin(), ids.end());
    for (std::size_t i = 0; i < cells.size(); ++i) {
      cells[i].sequence.store(i, std::memory_order_relaxed);
    }
  }

  bool accepts(const CanFrame& frame) const noexcept {
    if (frame.error || ids.empty()) return true;
    return std::binary_search(ids.begin(), ids.end(), frame.id);
  }

  // Any thread. False when full.
  bool push(const CanFrame& frame, std::int64_t stamp_ns) noexcept {
    std::size_t pos = enqueue_pos.load(std::memory_order_relaxed);
    Cell* cell = nullptr;
    for (;;) {
      cell = &cells[pos & mask];
      const std::size_t seq = cell->sequence.load(std::memory_order_acquire);
      const auto diff = static_cast<std::intptr_t>(seq) - static_cast<std::intptr_t>(pos);
      if (diff == 0) {
        if (enqueue_pos.compare_exchange_weak(pos, pos + 1, std::memory_order_relaxed)) break;
      } else if (diff < 0) {
        return false;
      } else {
        pos = enqueue_pos.load(std::memory_order_relaxed);
      }
    }
    cell->frame = frame;
    cell->stamp_ns = stamp_ns;
    cell->sequence.store(pos + 1, std::memory_order_release);
    // Wake the consumer if it sleeps. seq_cst on both sides (epoch RMW here, `waiting` store
    // in the consumer) rules out a lost wake-up; the futex compares the epoch atomically.
    epoch.fetch_add(1, std::memory_order_seq_cst);
    if (waiting.load(std::memory_order_seq_cst) != 0) futex_wake_one(&epoch);
    return true;
  }

  // Consumer thread only.
  bool pop(CanFrame& frame, std::int64_t& stamp_ns) noexcept {
    Cell& cell = cells[dequeue_pos & mask];
    const std::size_t seq = cell.sequence.load(std::memory_order_acquire);
    if (seq != dequeue_pos + 1) return false;
    frame = cell.frame;
    stamp_ns = cell.stamp_ns;
    cell.sequence.store(dequeue_pos + mask + 1, std::memory_order_release);
    ++dequeue_pos;
    return true;
  }

  std::vector<std::uint32_t> ids;  // sorted; read-only after construction
  std::string name;
  std::vector<Cell> cells;
  std::size_t mask;
  alignas(64) std::atomic<std::size_t> enqueue_pos{0};
  alignas(64) std::size_t dequeue_pos = 0;
  std::atomic<std::uint32_t> epoch{0};
  std::atomic<std::uint32_t> waiting{0};
  std::atomic<bool> open{true};

  // TransportCounters, as relaxed atomics. tx_* are written by the owner, rx_dropped by any
  // sender, the rest by the owner.
  std::atomic<std::uint64_t> tx_frames{0}, tx_queue_full{0}, tx_errors{0}, rx_frames{0},
      rx_errors{0}, rx_dropped{0}, error_frames{0}, bus_off{0}, error_passive{0},
      controller_problems{0}, restarts{0}, link_changes{0};

  // Written by the owner (error frames) and by the test hooks (any thread).
  std::atomic<LinkState> link_state{LinkState::kOk};
  std::atomic<TxStatus> send_failure{TxStatus::kOk};
  std::atomic<RxStatus> receive_failure{RxStatus::kFrame};  // kFrame: none

  void set_link_state(LinkState next) noexcept {
    if (link_state.exchange(next, std::memory_order_relaxed) != next) bump(link_changes);
  }
};

struct VirtualBusState {
  std::mutex open_mutex;  // serialises open_endpoint only
  std::vector<std::unique_ptr<VirtualEndpointState>> owned;
  std::array<std::atomic<VirtualEndpointState*>, VirtualBus::kMaxEndpoints> slots{};
  std::atomic<std::size_t> slot_count{0};
  std::atomic<std::size_t> open_count{0};
};

}  // namespace detail

namespace {

class VirtualEndpoint final : public CanTransport {
 public:
  VirtualEndpoint(std::shared_ptr<detail::VirtualBusState> bus, detail::VirtualEndpointState* self)
      : bus_(std::move(bus)), self_(self) {}

  ~VirtualEndpoint() override {
    self_->open.store(false, std::memory_order_release);
    bus_->open_count.fetch_sub(1, std::memory_order_relaxed);
  }

  TxStatus rt_send(const CanFrame& frame) noexcept override {
    if (!valid_payload_length(frame.length, frame.fd) || (frame.fd && frame.remote)) {
      bump(self_->tx_errors);
      return TxStatus::kError;
    }
    const TxStatus injected = self_->send_failure.load(std::memory_order_relaxed);
    if (injected != TxStatus::kOk) {
      bump(injected == TxStatus::kQueueFull ? self_->tx_queue_full : self_->tx_errors);
      return injected;
    }
    const std::int64_t stamp = monotonic_ns();
    const std::size_t n = bus_->slot_count.load(std::memory_order_acquire);
    for (std::size_t i = 0; i < n; ++i) {
      detail::VirtualEndpointState* peer = bus_->slots[i].load(std::memory_order_acquire);
      if (peer == nullptr || peer == self_ || !peer->open.load(std::memory_order_acquire)) {
        continue;
      }
      if (!peer->accepts(frame)) continue;
      if (!peer->push(frame, stamp)) bump(peer->rx_dropped);
    }
    bump(self_->tx_frames);
    return TxStatus::kOk;
  }

  RxStatus rt_receive(CanFrame& frame, std::int64_t timeout_ns,
                      std::int64_t* rx_timestamp_ns) noexcept override {
    const RxStatus injected = self_->receive_failure.load(std::memory_order_relaxed);
    if (injected == RxStatus::kTimeout) {
      if (timeout_ns > 0) sleep_ns(timeout_ns);
      return injected;
    }
    if (injected != RxStatus::kFrame) {
      bump(self_->rx_errors);
      return injected;
    }
    std::int64_t deadline = 0;
    for (;;) {
      std::int64_t stamp = 0;
      if (try_pop(frame, stamp)) {
        if (frame.error) continue;  // counted in try_pop, never returned
        if (rx_timestamp_ns != nullptr) *rx_timestamp_ns = stamp;
        bump(self_->rx_frames);
        return RxStatus::kFrame;
      }
      if (timeout_ns <= 0) return RxStatus::kTimeout;
      const std::int64_t now = monotonic_ns();
      if (deadline == 0) deadline = now + timeout_ns;
      if (now >= deadline) return RxStatus::kTimeout;
      // Announce the wait, then re-check the queue before sleeping (see push()).
      const std::uint32_t seen = self_->epoch.load(std::memory_order_seq_cst);
      self_->waiting.store(1, std::memory_order_seq_cst);
      if (try_pop(frame, stamp)) {
        self_->waiting.store(0, std::memory_order_relaxed);
        if (frame.error) continue;
        if (rx_timestamp_ns != nullptr) *rx_timestamp_ns = stamp;
        bump(self_->rx_frames);
        return RxStatus::kFrame;
      }
      futex_wait(&self_->epoch, seen, deadline - now);
      self_->waiting.store(0, std::memory_order_relaxed);
    }
  }

  TransportCounters counters() const override {
    auto r = [](const std::atomic<std::uint64_t>& c) { return c.load(std::memory_order_relaxed); };
    TransportCounters c;
    c.tx_frames = r(self_->tx_frames);
    c.tx_queue_full = r(self_->tx_queue_full);
    c.tx_errors = r(self_->tx_errors);
    c.rx_frames = r(self_->rx_frames);
    c.rx_errors = r(self_->rx_errors);
    c.rx_dropped = r(self_->rx_dropped);
    c.error_frames = r(self_->error_frames);
    c.bus_off = r(self_->bus_off);
    c.error_passive = r(self_->error_passive);
    c.controller_problems = r(self_->controller_problems);
    c.restarts = r(self_->restarts);
    c.link_changes = r(self_->link_changes);
    return c;
  }

  LinkState rt_link_state() const noexcept override {
    return self_->link_state.load(std::memory_order_relaxed);
  }

  detail::VirtualEndpointState& state() noexcept { return *self_; }

 private:
  // Pops one entry; error frames are decoded and counted here.
  bool try_pop(CanFrame& frame, std::int64_t& stamp) noexcept {
    if (!self_->pop(frame, stamp)) return false;
    if (frame.error) {
      const CanErrorInfo info = decode_error_frame(frame);
      bump(self_->error_frames);
      if (info.bus_off) bump(self_->bus_off);
      if (info.error_passive) bump(self_->error_passive);
      if (info.controller_problem) bump(self_->controller_problems);
      if (info.restarted) bump(self_->restarts);
      self_->set_link_state(
          link_state_after_error_frame(self_->link_state.load(std::memory_order_relaxed), info));
    }
    return true;
  }

  std::shared_ptr<detail::VirtualBusState> bus_;
  detail::VirtualEndpointState* self_;
};

}  // namespace

VirtualBus::VirtualBus() : state_(std::make_shared<detail::VirtualBusState>()) {}

VirtualBus::~VirtualBus() = default;

std::unique_ptr<CanTransport> VirtualBus::open(const VirtualEndpointOptions& options) {
  if (options.queue_capacity < 2 || options.queue_capacity > (std::size_t{1} << 24)) {
    throw std::invalid_argument("virtual CAN endpoint queue_capacity must be in 2..2^24, got " +
                                std::to_string(options.queue_capacity));
  }
  std::lock_guard<std::mutex> lock(state_->open_mutex);
  const std::size_t index = state_->slot_count.load(std::memory_order_relaxed);
  if (index >= kMaxEndpoints) {
    throw std::length_error("virtual CAN bus: more than " + std::to_string(kMaxEndpoints) +
                            " endpoints opened");
  }
  state_->owned.push_back(std::make_unique<detail::VirtualEndpointState>(options));
  detail::VirtualEndpointState* ep = state_->owned.back().get();
  state_->open_count.fetch_add(1, std::memory_order_relaxed);
  // Publish the fully built endpoint, then make its slot visible to senders.
  state_->slots[index].store(ep, std::memory_order_release);
  state_->slot_count.store(index + 1, std::memory_order_release);
  return std::make_unique<VirtualEndpoint>(state_, ep);
}

std::unique_ptr<CanTransport> VirtualBus::open_endpoint(std::vector<std::uint32_t> receive_ids,
                                                        std::size_t queue_capacity) {
  VirtualEndpointOptions options;
  options.receive_ids = std::move(receive_ids);
  options.queue_capacity = queue_capacity;
  return open(options);
}

std::size_t VirtualBus::open_endpoints() const {
  return state_->open_count.load(std::memory_order_relaxed);
}

namespace {

template <typename F>
void for_each_endpoint(detail::VirtualBusState& bus, F&& f) {
  const std::size_t n = bus.slot_count.load(std::memory_order_acquire);
  for (std::size_t i = 0; i < n; ++i) {
    if (detail::VirtualEndpointState* ep = bus.slots[i].load(std::memory_order_acquire)) f(*ep);
  }
}

detail::VirtualEndpointState* endpoint_state(CanTransport& endpoint) {
  auto* virtual_endpoint = dynamic_cast<VirtualEndpoint*>(&endpoint);
  return virtual_endpoint != nullptr ? &virtual_endpoint->state() : nullptr;
}

}  // namespace

void VirtualBus::inject_link_state(LinkState state) {
  for_each_endpoint(*state_,
                    [state](detail::VirtualEndpointState& ep) { ep.set_link_state(state); });
}

void VirtualBus::inject_send_failure(TxStatus status) {
  for_each_endpoint(*state_, [status](detail::VirtualEndpointState& ep) {
    ep.send_failure.store(status, std::memory_order_relaxed);
  });
}

void VirtualBus::inject_receive_failure(RxStatus status) {
  for_each_endpoint(*state_, [status](detail::VirtualEndpointState& ep) {
    ep.receive_failure.store(status, std::memory_order_relaxed);
  });
}

bool VirtualBus::inject_link_state(CanTransport& endpoint, LinkState state) {
  detail::VirtualEndpointState* ep = endpoint_state(endpoint);
  if (ep != nullptr) ep->set_link_state(state);
  return ep != nullptr;
}

bool VirtualBus::inject_send_failure(CanTransport& endpoint, TxStatus status) {
  detail::VirtualEndpointState* ep = endpoint_state(endpoint);
  if (ep != nullptr) ep->send_failure.store(status, std::memory_order_relaxed);
  return ep != nullptr;
}

bool VirtualBus::inject_receive_failure(CanTransport& endpoint, RxStatus status) {
  detail::VirtualEndpointState* ep = endpoint_state(endpoint);
  if (ep != nullptr) ep->receive_failure.store(status, std::memory_order_relaxed);
  return ep != nullptr;
}

}  // namespace stagectl
