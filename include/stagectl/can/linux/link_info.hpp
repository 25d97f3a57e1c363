#pragma once
// What the kernel says about a network interface's CAN set-up, read over rtnetlink
// (RTM_GETLINK), and the comparison with the configuration (can.bitrate, can.data_bitrate,
// can.fd, can.brs). The daemon checks the bit timing at start-up and refuses to run on a
// mismatch; it never sets bit rates itself (that needs CAP_NET_ADMIN and belongs to the system's
// network set-up: `ip link` or systemd-networkd, docs/service.md "Bit rates").
//
// Split in two so that the parser is tested without a kernel:
// - parse_link_reply: the bytes of the kernel's reply (netlink messages) → LinkInfo. It trusts
//   no length in the reply: a truncated or garbage reply is a LinkInfoError naming the byte
//   offset, never a read past the buffer.
// - query_link_info: the socket query (socket(AF_NETLINK, NETLINK_ROUTE), works without
//   AF_CAN support and without privileges).
//
// The kernel's layout (include/uapi/linux/if_link.h, rtnetlink.h, can/netlink.h;
// drivers/net/can/dev/netlink.c can_fill_info): RTM_NEWLINK carries struct ifinfomsg, then
// attributes; IFLA_OPERSTATE (u8, RFC 2863), IFLA_LINKINFO nests IFLA_INFO_KIND (a string:
// "can" for every CAN controller driver, SPI, PCI or USB alike; "vcan", "vxcan" for the virtual
// ones; absent for loopback or Ethernet) and IFLA_INFO_DATA, which for kind "can" nests
// IFLA_CAN_BITTIMING (struct can_bittiming, sent only once a bit rate is set),
// IFLA_CAN_DATA_BITTIMING (the same, FD data phase, only when set), IFLA_CAN_CTRLMODE (struct
// can_ctrlmode {mask, flags}; CAN_CTRLMODE_FD = 0x20) and IFLA_CAN_STATE (u32, enum can_state).
//
// Thread contract: start-up code only (allocates, throws, does a syscall).

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace stagectl {

// The configured timing the interface must run (can.bitrate, can.data_bitrate, can.fd, can.brs;
// the runtime fills it from CanParams: this layer does not see the configuration).
struct CanTimingConfig {
  std::int64_t bitrate = 1000000;       // can.bitrate [bit/s]
  std::int64_t data_bitrate = 8000000;  // can.data_bitrate [bit/s]
  bool fd = true;                       // can.fd
  bool brs = true;                      // can.brs
};

// A reply that cannot be parsed, a query that failed, an interface that does not exist.
class LinkInfoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// struct can_bittiming, field for field (static_assert against the kernel's in the .cpp).
struct CanBitTiming {
  std::uint32_t bitrate = 0;       // [bit/s]
  std::uint32_t sample_point = 0;  // [0.1 %] (875: 87.5 %)
  std::uint32_t tq = 0;            // time quantum [ns]
  std::uint32_t prop_seg = 0;      // [tq]
  std::uint32_t phase_seg1 = 0;    // [tq]
  std::uint32_t phase_seg2 = 0;    // [tq]
  std::uint32_t sjw = 0;           // [tq]
  std::uint32_t brp = 0;           // bit-rate prescaler
};

// enum can_state.
enum class CanControllerState : std::uint32_t {
  kErrorActive = 0,
  kErrorWarning,
  kErrorPassive,
  kBusOff,
  kStopped,
  kSleeping,
};
std::string can_controller_state_name(std::uint32_t state);

// CAN_CTRLMODE_FD (can/netlink.h).
inline constexpr std::uint32_t kCanCtrlModeFd = 0x20;

struct LinkInfo {
  std::string name;            // IFLA_IFNAME (the queried name when the reply has none)
  int index = 0;               // ifi_index
  unsigned int flags = 0;      // ifi_flags (IFF_UP, ...)
  std::string kind;            // IFLA_INFO_KIND; empty: the link has none (lo, Ethernet)
  std::uint8_t operstate = 0;  // IFLA_OPERSTATE (IF_OPER_*)
  bool has_operstate = false;
  std::optional<CanBitTiming> bittiming;       // kind "can", once a bit rate is set
  std::optional<CanBitTiming> data_bittiming;  // kind "can", FD data phase, once set
  std::optional<std::uint32_t> ctrlmode;       // can_ctrlmode.flags
  std::optional<std::uint32_t> can_state;      // enum can_state

  bool fd_mode() const noexcept { return ctrlmode && (*ctrlmode & kCanCtrlModeFd) != 0; }
  // "up", "down", "lowerlayerdown", "unknown", ... (RFC 2863 names as `ip link` prints them).
  std::string operstate_name() const;
  // One line for the log: kind, operstate, bit rates, FD mode, controller state.
  std::string describe() const;
};

// The bytes of the kernel's reply to RTM_GETLINK (one or more netlink messages). `queried` is
// the interface name asked for (for messages). Throws LinkInfoError: NLMSG_ERROR with an errno
// (ENODEV: "no interface named ..."), a truncated message or attribute, no RTM_NEWLINK at all.
LinkInfo parse_link_reply(std::span<const std::byte> reply, const std::string& queried);

// RTM_GETLINK for `interface` over a NETLINK_ROUTE socket (1 s receive timeout), parsed with
// parse_link_reply. Throws LinkInfoError.
LinkInfo query_link_info(const std::string& interface);

// One difference between the configuration and an interface.
struct LinkMismatch {
  std::string key;         // the config key: can.bitrate, can.data_bitrate, can.fd,
                           // can.interface / can.tx_interface / can.rx_interface (wrong kind)
  std::string configured;  // the configured value, as written in the YAML
  std::string actual;      // what the interface reports
  std::string message;     // the whole sentence, with the fix
};

struct LinkCheck {
  bool skipped = false;            // a virtual link (vcan, vxcan): no bit timing to check
  std::vector<std::string> notes;  // informative lines for the log (skips, FD-mode on classic)
  std::vector<LinkMismatch> mismatches;
  bool ok() const noexcept { return mismatches.empty(); }
};

// The rules (docs/service.md "Bit rates"):
// - kind vcan or vxcan: skipped (a note says so);
// - kind can: bittiming.bitrate == can.bitrate; with can.fd the controller must have FD mode on
//   and, with can.brs, data_bittiming.bitrate == can.data_bitrate; without can.fd an FD-mode
//   controller is accepted (it sends and receives classic frames) with a note;
// - any other kind (none, "ifb", "veth", an unknown one): a mismatch on `interface_key`.
// `interface_key` names the config key that chose this interface (can.interface,
// can.tx_interface or can.rx_interface).
LinkCheck check_link(const LinkInfo& link, const CanTimingConfig& can,
                     const std::string& interface_key = "can.interface");

// The commands that set the configured timing on `interface`: `ip link` lines and the
// systemd-networkd [CAN] section. Part of every bit-timing mismatch message.
std::string link_fix_hint(const std::string& interface, const CanTimingConfig& can);

// An interface to check and the config key that chose it.
struct CanLinkUse {
  std::string key;  // can.interface, can.tx_interface, can.rx_interface
  std::string interface;
};

// The start-up check: queries each interface through `query` (query_link_info when empty; an
// interface listed twice is queried once), checks it, hands every note to `note` (the log; may
// be empty), and throws std::invalid_argument with every mismatch's message (one per line) when
// any interface does not match. A failed query (no such interface) is rethrown as a
// LinkInfoError naming the config key.
void verify_can_links(const CanTimingConfig& can, const std::vector<CanLinkUse>& links,
                      const std::function<void(const std::string&)>& note,
                      const std::function<LinkInfo(const std::string&)>& query = {});

}  // namespace stagectl
