#include "stagectl/can/linux/socketcan.hpp"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <linux/time_types.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>

namespace stagectl {

// The core restates the error-frame layout without Linux headers; keep both in step.
static_assert(CanErrorClass::kTxTimeout == CAN_ERR_TX_TIMEOUT);
static_assert(CanErrorClass::kLostArbitration == CAN_ERR_LOSTARB);
static_assert(CanErrorClass::kController == CAN_ERR_CRTL);
static_assert(CanErrorClass::kProtocol == CAN_ERR_PROT);
static_assert(CanErrorClass::kTransceiver == CAN_ERR_TRX);
static_assert(CanErrorClass::kNoAck == CAN_ERR_ACK);
static_assert(CanErrorClass::kBusOff == CAN_ERR_BUSOFF);
static_assert(CanErrorClass::kBusError == CAN_ERR_BUSERROR);
static_assert(CanErrorClass::kRestarted == CAN_ERR_RESTARTED);
static_assert(CanControllerStatus::kRxOverflow == CAN_ERR_CRTL_RX_OVERFLOW);
static_assert(CanControllerStatus::kTxOverflow == CAN_ERR_CRTL_TX_OVERFLOW);
static_assert(CanControllerStatus::kRxWarning == CAN_ERR_CRTL_RX_WARNING);
static_assert(CanControllerStatus::kTxWarning == CAN_ERR_CRTL_TX_WARNING);
static_assert(CanControllerStatus::kRxPassive == CAN_ERR_CRTL_RX_PASSIVE);
static_assert(CanControllerStatus::kTxPassive == CAN_ERR_CRTL_TX_PASSIVE);
static_assert(CanControllerStatus::kActive == CAN_ERR_CRTL_ACTIVE);
static_assert(sizeof(canfd_frame) == CANFD_MTU && CANFD_MTU == 72);
static_assert((kSocketCanErrorClasses & ~CAN_ERR_MASK) == 0);
static_assert(std::atomic<LinkState>::is_always_lock_free);

LinkState link_state_after_error_frame(LinkState current, const CanErrorInfo& info) noexcept {
  if (current == LinkState::kNoDevice || !info.is_error_frame) return current;
  if (info.bus_off) return LinkState::kBusOff;
  LinkState next = current;
  // An error frame arrived, so the interface is up.
  if (next == LinkState::kNetDown) next = LinkState::kOk;
  constexpr std::uint8_t kPassive =
      CanControllerStatus::kRxPassive | CanControllerStatus::kTxPassive;
  constexpr std::uint8_t kBelowPassive = CanControllerStatus::kActive |
                                         CanControllerStatus::kRxWarning |
                                         CanControllerStatus::kTxWarning;
  const std::uint8_t status = info.controller_problem ? info.controller_status : 0;
  // The kernel reports a state change with the new state's bits (can_change_state): warning or
  // active without passive means the controller is back below error-passive.
  if (info.restarted || ((status & kBelowPassive) != 0 && (status & kPassive) == 0)) {
    next = LinkState::kOk;
  }
  if ((status & kPassive) != 0) next = LinkState::kErrorPassive;
  return next;
}

LinkState link_state_after_errno(LinkState current, int err) noexcept {
  if (current == LinkState::kNoDevice) return current;
  // ENODEV: the raw socket's notifier saw the interface unregister (it unbinds the socket);
  // ENXIO: a send on such an unbound socket finds no interface.
  if (err == ENODEV || err == ENXIO) return LinkState::kNoDevice;
  if (err == ENETDOWN) return LinkState::kNetDown;
  return current;
}

LinkState link_state_after_success(LinkState current) noexcept {
  return current == LinkState::kNetDown ? LinkState::kOk : current;
}

TxStatus tx_status_for_errno(int err) noexcept {
  if (err == EAGAIN || err == EWOULDBLOCK || err == ENOBUFS) return TxStatus::kQueueFull;
  if (err == ENETDOWN) return TxStatus::kNetDown;
  if (err == ENODEV || err == ENXIO) return TxStatus::kNoDevice;
  return TxStatus::kError;
}

RxStatus rx_status_for_errno(int err) noexcept {
  if (err == EAGAIN || err == EWOULDBLOCK || err == EINTR) return RxStatus::kTimeout;
  if (err == ENETDOWN) return RxStatus::kNetDown;
  if (err == ENODEV || err == ENXIO) return RxStatus::kNoDevice;
  return RxStatus::kError;
}

namespace {

constexpr const char* kNoCanHint =
    "this kernel has no CAN support; run under tools/uml-run (User-Mode Linux with vcan) or set "
    "can.interface: virtual";

std::string errno_text(int err) {
  return std::strerror(err);
}

std::int64_t to_ns(const timespec& ts) noexcept {
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

std::int64_t now_ns(clockid_t clock) noexcept {
  timespec ts{};
  clock_gettime(clock, &ts);
  return to_ns(ts);
}

// ppoll(2) as the kernel implements it: it writes the time left back into *left, so a wait
// that resumes (after an error frame, EINTR) keeps its original deadline without reading the
// clock. glibc's ppoll() copies the timeout and hides that, hence the raw call.
int ppoll_time_left(pollfd* p, __kernel_timespec* left) noexcept {
#if defined(SYS_ppoll_time64)
  return static_cast<int>(syscall(SYS_ppoll_time64, p, 1, left, nullptr, 0));
#else
  static_assert(sizeof(timespec) == sizeof(__kernel_timespec));
  return static_cast<int>(syscall(SYS_ppoll, p, 1, left, nullptr, 0));
#endif
}

void bump(std::atomic<std::uint64_t>& c) noexcept {
  c.fetch_add(1, std::memory_order_relaxed);
}

std::string interface_hint(const std::string& name) {
  return "create it with: ip link add dev " + name + " type vcan && ip link set " + name +
         " mtu 72 up (for a virtual interface), or run under tools/uml-run, or set "
         "can.interface: virtual";
}

// Opens and binds a raw socket; throws std::runtime_error. Shared by the constructor and the
// availability probes.
int open_bound_socket(const std::string& name, bool fd) {
  if (name.empty() || name.size() >= IFNAMSIZ) {
    throw std::runtime_error("CAN interface name '" + name + "' must have 1.." +
                             std::to_string(IFNAMSIZ - 1) + " characters");
  }
  const int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (s < 0) {
    const int err = errno;
    throw std::runtime_error("socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: " + errno_text(err) +
                             " — " + kNoCanHint);
  }
  auto fail = [s](const std::string& message) {
    close(s);
    throw std::runtime_error(message);
  };
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, name.c_str(), name.size() + 1);
  if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
    const int err = errno;
    fail("CAN interface '" + name + "' not found (SIOCGIFINDEX: " + errno_text(err) + ") — " +
         interface_hint(name));
  }
  const int ifindex = ifr.ifr_ifindex;
  if (ioctl(s, SIOCGIFFLAGS, &ifr) == 0 && (ifr.ifr_flags & IFF_UP) == 0) {
    fail("CAN interface '" + name + "' is down — bring it up with: ip link set " + name + " up");
  }
  if (fd) {
    std::memcpy(ifr.ifr_name, name.c_str(), name.size() + 1);
    if (ioctl(s, SIOCGIFMTU, &ifr) == 0 && ifr.ifr_mtu != CANFD_MTU) {
      fail("CAN interface '" + name + "' has MTU " + std::to_string(ifr.ifr_mtu) +
           ", CAN FD needs 72 — set it with: ip link set " + name + " down && ip link set " + name +
           " mtu 72 up, or set can.fd: false (classic CAN: check the bus load, stagectl busload)");
    }
    const int on = 1;
    if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) < 0) {
      const int err = errno;
      fail("setsockopt(CAN_RAW_FD_FRAMES) failed: " + errno_text(err) +
           " — the kernel lacks CAN FD support; set can.fd: false (classic CAN: check the bus "
           "load, stagectl busload)");
    }
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifindex;
  if (bind(s, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) {
    const int err = errno;
    fail("bind() to CAN interface '" + name + "' failed: " + errno_text(err));
  }
  return s;
}

}  // namespace

SocketCanTransport::SocketCanTransport(const std::string& interface, bool fd,
                                       std::vector<std::uint32_t> receive_ids)
    : SocketCanTransport([&] {
        SocketCanOptions o;
        o.interface = interface;
        o.fd = fd;
        o.receive_ids = std::move(receive_ids);
        return o;
      }()) {}

SocketCanTransport::SocketCanTransport(const SocketCanOptions& options) : options_(options) {
  for (std::uint32_t id : options_.receive_ids) {
    if (id > CAN_EFF_MASK) {
      throw std::runtime_error("CAN receive id " + std::to_string(id) + " exceeds 29 bits");
    }
  }
  fd_ = open_bound_socket(options_.interface, options_.fd);
  auto fail = [this](const std::string& what) {
    const int err = errno;
    close(fd_);
    fd_ = -1;
    throw std::runtime_error("setsockopt(" + what + ") on CAN interface '" + options_.interface +
                             "' failed: " + errno_text(err));
  };

  if (!options_.receive_ids.empty()) {
    std::vector<can_filter> filters;
    filters.reserve(options_.receive_ids.size());
    for (std::uint32_t id : options_.receive_ids) {
      // No EFF/RTR bits in the mask: extended/remote frames with our identifier pass and are
      // counted as wrong flags by the classifier instead of vanishing silently.
      filters.push_back(can_filter{id, CAN_EFF_MASK});
    }
    if (setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
                   static_cast<socklen_t>(filters.size() * sizeof(can_filter))) < 0) {
      fail("CAN_RAW_FILTER");
    }
  }
  if (options_.error_frames) {
    const can_err_mask_t mask = kSocketCanErrorClasses;
    if (setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask) < 0) {
      fail("CAN_RAW_ERR_FILTER");
    }
  }
  const int on = 1;
  if (setsockopt(fd_, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0) fail("SO_RXQ_OVFL");
  if (setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) < 0) fail("SO_TIMESTAMPNS");
  // The kernel clamps SO_SNDBUF to its minimum (SOCK_MIN_SNDBUF, a few frames' worth of skbs);
  // a small buffer makes a backed-up device show as EAGAIN on this socket rather than ENOBUFS
  // from the shared device queue.
  const int sndbuf = options_.send_buffer_bytes;
  if (setsockopt(fd_, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf) < 0) fail("SO_SNDBUF");
  if (options_.receive_buffer_bytes > 0) {
    const int rcvbuf = options_.receive_buffer_bytes;
    if (setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf) < 0) fail("SO_RCVBUF");
  }
  socklen_t len = sizeof send_buffer_bytes_;
  getsockopt(fd_, SOL_SOCKET, SO_SNDBUF, &send_buffer_bytes_, &len);
  // The device queue behind the socket (frames); documented, not set here: changing it needs
  // CAP_NET_ADMIN, which the daemon does not have (docs/service.md, "TX queue").
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, options_.interface.c_str(), options_.interface.size() + 1);
  if (ioctl(fd_, SIOCGIFTXQLEN, &ifr) == 0) tx_queue_length_ = ifr.ifr_qlen;
}

void SocketCanTransport::set_link_state(LinkState next) noexcept {
  if (next == link_state_.load(std::memory_order_relaxed)) return;
  link_state_.store(next, std::memory_order_relaxed);
  bump(link_changes_);
}

SocketCanTransport::~SocketCanTransport() {
  if (fd_ >= 0) close(fd_);
}

TxStatus SocketCanTransport::rt_send(const CanFrame& frame) noexcept {
  canid_t id = frame.id;
  if (frame.extended) {
    id = (id & CAN_EFF_MASK) | CAN_EFF_FLAG;
  } else {
    id &= CAN_SFF_MASK;
  }
  ssize_t n = -1;
  if (frame.fd && options_.fd) {
    if (!valid_payload_length(frame.length, true) || frame.remote) {
      bump(tx_errors_);
      return TxStatus::kError;
    }
    canfd_frame out{};
    out.can_id = id | (frame.error ? CAN_ERR_FLAG : 0u);
    out.len = frame.length;
    out.flags = frame.bit_rate_switch ? CANFD_BRS : 0;
    std::memcpy(out.data, frame.data, frame.length);
    n = write(fd_, &out, CANFD_MTU);
  } else {
    if (frame.length > CAN_MAX_DLEN) {
      bump(tx_errors_);
      return TxStatus::kError;
    }
    can_frame out{};
    out.can_id = id | (frame.remote ? CAN_RTR_FLAG : 0u) | (frame.error ? CAN_ERR_FLAG : 0u);
    out.len = frame.length;
    std::memcpy(out.data, frame.data, frame.length);
    n = write(fd_, &out, CAN_MTU);
  }
  if (n >= 0) {
    bump(tx_frames_);
    set_link_state(link_state_after_success(link_state_.load(std::memory_order_relaxed)));
    return TxStatus::kOk;
  }
  const int err = errno;
  const TxStatus status = tx_status_for_errno(err);
  if (status == TxStatus::kQueueFull) {
    bump(tx_queue_full_);
  } else {
    bump(tx_errors_);
    set_link_state(link_state_after_errno(link_state_.load(std::memory_order_relaxed), err));
  }
  return status;
}

RxStatus SocketCanTransport::read_one(CanFrame& frame, std::int64_t* rx_timestamp_ns) noexcept {
  iovec iov{frame_buffer_, sizeof frame_buffer_};
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control_buffer_;
  msg.msg_controllen = sizeof control_buffer_;
  const ssize_t n = recvmsg(fd_, &msg, MSG_DONTWAIT);
  if (n < 0) {
    const int err = errno;
    const RxStatus status = rx_status_for_errno(err);
    if (status == RxStatus::kTimeout) return status;
    bump(rx_errors_);
    set_link_state(link_state_after_errno(link_state_.load(std::memory_order_relaxed), err));
    return status;
  }

  std::int64_t stamp_realtime = 0;
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level != SOL_SOCKET) continue;
    if (c->cmsg_type == SCM_TIMESTAMPNS) {
      timespec ts{};
      std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
      stamp_realtime = to_ns(ts);
    } else if (c->cmsg_type == SO_RXQ_OVFL) {
      std::uint32_t drops = 0;
      std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
      // The kernel reports the socket's cumulative drop count (a wrapping u32).
      const std::uint32_t delta = drops - last_kernel_drops_;
      last_kernel_drops_ = drops;
      if (delta != 0) rx_dropped_.fetch_add(delta, std::memory_order_relaxed);
    }
  }

  if (n == static_cast<ssize_t>(CANFD_MTU)) {
    canfd_frame in{};
    std::memcpy(&in, frame_buffer_, sizeof in);
    frame.fd = true;
    frame.bit_rate_switch = (in.flags & CANFD_BRS) != 0;
    frame.remote = false;
    frame.length = in.len > CANFD_MAX_DLEN ? static_cast<std::uint8_t>(CANFD_MAX_DLEN) : in.len;
    frame.error = (in.can_id & CAN_ERR_FLAG) != 0;
    frame.extended = (in.can_id & CAN_EFF_FLAG) != 0;
    frame.id = frame.error ? (in.can_id & CAN_ERR_MASK)
                           : (in.can_id & (frame.extended ? CAN_EFF_MASK : CAN_SFF_MASK));
    std::memcpy(frame.data, in.data, frame.length);
  } else if (n == static_cast<ssize_t>(CAN_MTU)) {
    can_frame in{};
    std::memcpy(&in, frame_buffer_, sizeof in);
    frame.fd = false;
    frame.bit_rate_switch = false;
    frame.length = in.len > CAN_MAX_DLEN ? static_cast<std::uint8_t>(CAN_MAX_DLEN) : in.len;
    frame.error = (in.can_id & CAN_ERR_FLAG) != 0;
    frame.remote = (in.can_id & CAN_RTR_FLAG) != 0;
    frame.extended = (in.can_id & CAN_EFF_FLAG) != 0;
    frame.id = frame.error ? (in.can_id & CAN_ERR_MASK)
                           : (in.can_id & (frame.extended ? CAN_EFF_MASK : CAN_SFF_MASK));
    std::memcpy(frame.data, in.data, frame.length);
  } else {
    bump(rx_errors_);
    return RxStatus::kError;
  }
  set_link_state(link_state_after_success(link_state_.load(std::memory_order_relaxed)));

  if (rx_timestamp_ns != nullptr) {
    *rx_timestamp_ns = stamp_realtime != 0 ? stamp_realtime - realtime_offset(stamp_realtime) : 0;
  }
  return RxStatus::kFrame;
}

std::int64_t SocketCanTransport::realtime_offset(std::int64_t stamp_realtime) noexcept {
  // The offset moves only when CLOCK_REALTIME is stepped or slewed (NTP slews at most 500 ppm:
  // 5 µs per kOffsetRefreshNs). A step shows as stamps outside the window and is picked up at
  // the next frame; a smaller forward step lingers at most kOffsetRefreshNs.
  if (offset_stamp_ns_ == 0 || stamp_realtime < offset_stamp_ns_ ||
      stamp_realtime - offset_stamp_ns_ >= kOffsetRefreshNs) {
    // Monotonic on both sides of the realtime read, the midpoint against it: the reads are a
    // system call each (~70 µs apiece under User-Mode Linux), so one-sided pairs would be off
    // by that much.
    const std::int64_t mono_before = now_ns(CLOCK_MONOTONIC);
    const std::int64_t real = now_ns(CLOCK_REALTIME);
    const std::int64_t mono_after = now_ns(CLOCK_MONOTONIC);
    realtime_offset_ns_ = real - (mono_before + (mono_after - mono_before) / 2);
    offset_stamp_ns_ = stamp_realtime;
  }
  return realtime_offset_ns_;
}

RxStatus SocketCanTransport::rt_receive(CanFrame& frame, std::int64_t timeout_ns,
                                        std::int64_t* rx_timestamp_ns) noexcept {
  // Every guest system call counts under User-Mode Linux (docs/vcan-harness.md, "Where a
  // lockstep cycle's time goes"). A receive with a timeout either reads first (1 call when a
  // frame is queued, 3 when not: EAGAIN, ppoll, recvmsg) or waits first (2 either way). Which
  // is cheaper depends on the caller's rhythm, and that repeats: the lockstep drive always waits
  // for the answer to the frame it just sent, while the loop on the other end usually finds the
  // next sample queued. So each receive does what would have been right for the previous one.
  __kernel_timespec left{};
  left.tv_sec = timeout_ns > 0 ? timeout_ns / 1000000000 : 0;
  left.tv_nsec = timeout_ns > 0 ? timeout_ns % 1000000000 : 0;
  bool wait = timeout_ns > 0 && !read_first_;
  bool first = true;
  for (;;) {
    if (wait) {
      pollfd p{fd_, POLLIN, 0};
      const int r = ppoll_time_left(&p, &left);
      if (r < 0 && errno != EINTR) {
        bump(rx_errors_);
        return RxStatus::kError;
      }
      if (r == 0) return RxStatus::kTimeout;
      if (r < 0) continue;  // EINTR: the rest of the time, `left`
      // POLLERR: a pending socket error (ENETDOWN, ENODEV) that the recvmsg returns.
      if (first) {
        // Ready without having waited (only this call's own kernel time went by): a read
        // first would have done.
        const std::int64_t waited =
            timeout_ns - (static_cast<std::int64_t>(left.tv_sec) * 1000000000 + left.tv_nsec);
        read_first_ = waited < kImmediateNs;
      }
    } else if (first && timeout_ns > 0) {
      read_first_ = true;  // tentatively; an EAGAIN below says otherwise
    }
    const bool read_before_waiting = first && !wait;
    first = false;
    const RxStatus status = read_one(frame, rx_timestamp_ns);
    if (status == RxStatus::kTimeout) {
      if (read_before_waiting && timeout_ns > 0) read_first_ = false;
      // Nothing queued (after a wake-up: the frame went to another reader, or a spurious one).
      if (timeout_ns <= 0 || (left.tv_sec == 0 && left.tv_nsec == 0)) return status;
      wait = true;
      continue;
    }
    if (status != RxStatus::kFrame) return status;
    if (!frame.error) {
      bump(rx_frames_);
      return RxStatus::kFrame;
    }
    const CanErrorInfo info = decode_error_frame(frame);
    bump(error_frames_);
    if (info.bus_off) bump(bus_off_);
    if (info.error_passive) bump(error_passive_);
    if (info.controller_problem) bump(controller_problems_);
    if (info.restarted) bump(restarts_);
    set_link_state(link_state_after_error_frame(link_state_.load(std::memory_order_relaxed), info));
    // Error frames are counted, never returned: read on (what else is queued first), then wait
    // the rest of the time.
    wait = false;
  }
}

TransportCounters SocketCanTransport::counters() const {
  auto r = [](const std::atomic<std::uint64_t>& c) { return c.load(std::memory_order_relaxed); };
  TransportCounters c;
  c.tx_frames = r(tx_frames_);
  c.tx_queue_full = r(tx_queue_full_);
  c.tx_errors = r(tx_errors_);
  c.rx_frames = r(rx_frames_);
  c.rx_errors = r(rx_errors_);
  c.rx_dropped = r(rx_dropped_);
  c.error_frames = r(error_frames_);
  c.bus_off = r(bus_off_);
  c.error_passive = r(error_passive_);
  c.controller_problems = r(controller_problems_);
  c.restarts = r(restarts_);
  c.link_changes = r(link_changes_);
  return c;
}

bool SocketCanTransport::kernel_supports_can(std::string* reason) {
  const int s = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (s < 0) {
    const int err = errno;
    if (reason != nullptr) {
      *reason = "socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: " + errno_text(err) + " — " + kNoCanHint;
    }
    return false;
  }
  close(s);
  return true;
}

bool SocketCanTransport::interface_usable(const std::string& interface, bool fd,
                                          std::string* reason) {
  try {
    close(open_bound_socket(interface, fd));
    return true;
  } catch (const std::runtime_error& e) {
    if (reason != nullptr) *reason = e.what();
    return false;
  }
}

}  // namespace stagectl
