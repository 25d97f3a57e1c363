#include "stagectl/can/linux/link_info.hpp"

#include <linux/can/netlink.h>
#include <linux/if.h>
#include <linux/if_link.h>
#include <linux/netlink.h>
#include <linux/rtnetlink.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <set>
#include <sstream>

namespace stagectl {

static_assert(sizeof(CanBitTiming) == sizeof(can_bittiming));
static_assert(kCanCtrlModeFd == CAN_CTRLMODE_FD);
static_assert(static_cast<std::uint32_t>(CanControllerState::kBusOff) == CAN_STATE_BUS_OFF);
static_assert(static_cast<std::uint32_t>(CanControllerState::kSleeping) == CAN_STATE_SLEEPING);

namespace {

constexpr std::size_t align4(std::size_t n) {
  return (n + 3) & ~std::size_t{3};
}

template <typename T>
T load(std::span<const std::byte> bytes, std::size_t offset) {
  T value{};
  std::memcpy(&value, bytes.data() + offset, sizeof value);
  return value;
}

std::string at(std::size_t offset) {
  return "at byte " + std::to_string(offset);
}

// A NUL-terminated string attribute (the kernel includes the NUL; tolerate its absence).
std::string attr_string(std::span<const std::byte> payload) {
  std::string s;
  for (std::byte b : payload) {
    if (b == std::byte{0}) break;
    s.push_back(static_cast<char>(b));
  }
  return s;
}

// Calls f(type, payload, absolute offset of the payload) for every attribute in `area`, which
// starts at `base` bytes into the reply. Throws on an attribute whose length does not fit.
// Fewer than 4 bytes left over are padding (nla_ok stops there too).
template <typename F>
void for_each_attr(std::span<const std::byte> area, std::size_t base, const std::string& what,
                   const std::string& queried, F&& f) {
  std::size_t pos = 0;
  while (area.size() - pos >= sizeof(rtattr)) {
    const auto header = load<rtattr>(area, pos);
    const std::size_t len = header.rta_len;
    if (len < sizeof(rtattr) || len > area.size() - pos) {
      throw LinkInfoError("netlink reply for '" + queried + "' is truncated or corrupt: " + what +
                          " attribute " + at(base + pos) + " claims " + std::to_string(len) +
                          " bytes, " + std::to_string(area.size() - pos) + " remain");
    }
    const auto type = static_cast<unsigned>(header.rta_type & NLA_TYPE_MASK);
    f(type, area.subspan(pos + sizeof(rtattr), len - sizeof(rtattr)), base + pos + sizeof(rtattr));
    pos += align4(len);
    if (pos > area.size()) break;  // the last attribute's padding may be missing
  }
}

template <typename T>
T fixed_attr(std::span<const std::byte> payload, std::size_t offset, const char* name,
             const std::string& queried) {
  if (payload.size() < sizeof(T)) {
    throw LinkInfoError("netlink reply for '" + queried + "': " + name + " " + at(offset) +
                        " has " + std::to_string(payload.size()) + " bytes, expected " +
                        std::to_string(sizeof(T)));
  }
  return load<T>(payload, 0);
}

CanBitTiming to_timing(const can_bittiming& k) {
  return CanBitTiming{k.bitrate,    k.sample_point, k.tq,  k.prop_seg,
                      k.phase_seg1, k.phase_seg2,   k.sjw, k.brp};
}

void parse_can_data(std::span<const std::byte> area, std::size_t base, const std::string& queried,
                    LinkInfo& info) {
  for_each_attr(
      area, base, "IFLA_INFO_DATA", queried,
      [&](unsigned type, std::span<const std::byte> p, std::size_t off) {
        switch (type) {
          case IFLA_CAN_BITTIMING:
            info.bittiming =
                to_timing(fixed_attr<can_bittiming>(p, off, "IFLA_CAN_BITTIMING", queried));
            break;
          case IFLA_CAN_DATA_BITTIMING:
            info.data_bittiming =
                to_timing(fixed_attr<can_bittiming>(p, off, "IFLA_CAN_DATA_BITTIMING", queried));
            break;
          case IFLA_CAN_CTRLMODE:
            info.ctrlmode = fixed_attr<can_ctrlmode>(p, off, "IFLA_CAN_CTRLMODE", queried).flags;
            break;
          case IFLA_CAN_STATE:
            info.can_state = fixed_attr<std::uint32_t>(p, off, "IFLA_CAN_STATE", queried);
            break;
          default:
            break;
        }
      });
}

// IFLA_LINKINFO: the kind first, then the data, which is interpreted by kind (the kernel puts
// IFLA_INFO_KIND first; a reply with the data first is still read right).
void parse_linkinfo(std::span<const std::byte> area, std::size_t base, const std::string& queried,
                    LinkInfo& info) {
  std::span<const std::byte> data;
  std::size_t data_offset = 0;
  bool has_data = false;
  for_each_attr(area, base, "IFLA_LINKINFO", queried,
                [&](unsigned type, std::span<const std::byte> p, std::size_t off) {
                  if (type == IFLA_INFO_KIND) {
                    info.kind = attr_string(p);
                  } else if (type == IFLA_INFO_DATA) {
                    data = p;
                    data_offset = off;
                    has_data = true;
                  }
                });
  if (has_data && info.kind == "can") parse_can_data(data, data_offset, queried, info);
}

LinkInfo parse_newlink(std::span<const std::byte> message, std::size_t base,
                       const std::string& queried) {
  const std::size_t header = NLMSG_ALIGN(sizeof(nlmsghdr));
  if (message.size() < header + sizeof(ifinfomsg)) {
    throw LinkInfoError("netlink reply for '" + queried + "' is truncated: RTM_NEWLINK " +
                        at(base) + " has " + std::to_string(message.size()) +
                        " bytes, too few for its ifinfomsg");
  }
  const auto ifi = load<ifinfomsg>(message, header);
  LinkInfo info;
  info.name = queried;
  info.index = ifi.ifi_index;
  info.flags = ifi.ifi_flags;
  const std::size_t attrs = header + NLMSG_ALIGN(sizeof(ifinfomsg));
  if (attrs > message.size()) return info;
  for_each_attr(message.subspan(attrs), base + attrs, "IFLA", queried,
                [&](unsigned type, std::span<const std::byte> p, std::size_t off) {
                  switch (type) {
                    case IFLA_IFNAME:
                      info.name = attr_string(p);
                      break;
                    case IFLA_OPERSTATE:
                      info.operstate = fixed_attr<std::uint8_t>(p, off, "IFLA_OPERSTATE", queried);
                      info.has_operstate = true;
                      break;
                    case IFLA_LINKINFO:
                      parse_linkinfo(p, off, queried, info);
                      break;
                    default:
                      break;
                  }
                });
  return info;
}

std::string bit_rate_text(std::int64_t bits_per_s) {
  return std::to_string(bits_per_s) + " bit/s";
}

}  // namespace

std::string can_controller_state_name(std::uint32_t state) {
  switch (state) {
    case CAN_STATE_ERROR_ACTIVE:
      return "error-active";
    case CAN_STATE_ERROR_WARNING:
      return "error-warning";
    case CAN_STATE_ERROR_PASSIVE:
      return "error-passive";
    case CAN_STATE_BUS_OFF:
      return "bus-off";
    case CAN_STATE_STOPPED:
      return "stopped";
    case CAN_STATE_SLEEPING:
      return "sleeping";
    default:
      return "state " + std::to_string(state);
  }
}

std::string LinkInfo::operstate_name() const {
  if (!has_operstate) return "unknown";
  // IF_OPER_* (linux/if.h, RFC 2863), as `ip link` prints them.
  switch (operstate) {
    case IF_OPER_UNKNOWN:
      return "unknown";
    case IF_OPER_NOTPRESENT:
      return "notpresent";
    case IF_OPER_DOWN:
      return "down";
    case IF_OPER_LOWERLAYERDOWN:
      return "lowerlayerdown";
    case IF_OPER_TESTING:
      return "testing";
    case IF_OPER_DORMANT:
      return "dormant";
    case IF_OPER_UP:
      return "up";
    default:
      return "operstate " + std::to_string(operstate);
  }
}

std::string LinkInfo::describe() const {
  std::ostringstream s;
  s << name << ": kind " << (kind.empty() ? "none" : kind) << ", operstate " << operstate_name()
    << ((flags & IFF_UP) != 0 ? " (admin up)" : " (admin down)");
  if (kind == "can") {
    if (bittiming) {
      s << ", bitrate " << bittiming->bitrate << " sample-point " << bittiming->sample_point / 10
        << '.' << bittiming->sample_point % 10 << " %";
    } else {
      s << ", no bit rate set";
    }
    if (data_bittiming) {
      s << ", dbitrate " << data_bittiming->bitrate << " dsample-point "
        << data_bittiming->sample_point / 10 << '.' << data_bittiming->sample_point % 10 << " %";
    }
    s << ", FD mode " << (fd_mode() ? "on" : "off");
    if (can_state) s << ", controller " << can_controller_state_name(*can_state);
  }
  return s.str();
}

LinkInfo parse_link_reply(std::span<const std::byte> reply, const std::string& queried) {
  if (reply.size() < sizeof(nlmsghdr)) {
    throw LinkInfoError("netlink reply for '" + queried + "' is too short (" +
                        std::to_string(reply.size()) + " bytes, a message header needs " +
                        std::to_string(sizeof(nlmsghdr)) + ")");
  }
  std::size_t pos = 0;
  while (reply.size() - pos >= sizeof(nlmsghdr)) {
    const auto h = load<nlmsghdr>(reply, pos);
    const std::size_t len = h.nlmsg_len;
    if (len < sizeof(nlmsghdr) || len > reply.size() - pos) {
      throw LinkInfoError("netlink reply for '" + queried + "' is truncated or corrupt: message " +
                          at(pos) + " claims " + std::to_string(len) + " bytes, " +
                          std::to_string(reply.size() - pos) + " remain");
    }
    const std::span<const std::byte> message = reply.subspan(pos, len);
    if (h.nlmsg_type == NLMSG_ERROR) {
      const std::size_t header = NLMSG_ALIGN(sizeof(nlmsghdr));
      if (len < header + sizeof(int)) {
        throw LinkInfoError("netlink reply for '" + queried +
                            "' is truncated: NLMSG_ERROR without an error code " + at(pos));
      }
      const int error = -load<int>(message, header);
      if (error == ENODEV) {
        throw LinkInfoError("no network interface named '" + queried +
                            "' (RTM_GETLINK: " + std::strerror(error) +
                            ") — `ip -d link` lists the interfaces and their kinds");
      }
      if (error != 0) {
        throw LinkInfoError("RTM_GETLINK for '" + queried + "' failed: " + std::strerror(error));
      }
      // error 0: an acknowledgement; the link, if any, came before it.
    } else if (h.nlmsg_type == NLMSG_DONE) {
      break;
    } else if (h.nlmsg_type == RTM_NEWLINK) {
      return parse_newlink(message, pos, queried);
    }
    pos += align4(len);
    if (pos > reply.size()) break;
  }
  throw LinkInfoError("netlink reply for '" + queried + "' holds no RTM_NEWLINK message (" +
                      std::to_string(reply.size()) + " bytes)");
}

LinkInfo query_link_info(const std::string& interface) {
  if (interface.empty() || interface.size() >= IFNAMSIZ) {
    throw LinkInfoError("network interface name '" + interface + "' must have 1.." +
                        std::to_string(IFNAMSIZ - 1) + " characters");
  }
  const int s = socket(AF_NETLINK, SOCK_RAW | SOCK_CLOEXEC, NETLINK_ROUTE);
  if (s < 0) {
    const int err = errno;
    throw LinkInfoError(std::string("socket(AF_NETLINK, NETLINK_ROUTE) failed: ") +
                        std::strerror(err));
  }
  struct Closer {
    int fd;
    ~Closer() { close(fd); }
  } closer{s};
  // The kernel answers within microseconds; the timeout only keeps a broken kernel from
  // hanging the start-up.
  timeval tv{1, 0};
  setsockopt(s, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);

  struct {
    nlmsghdr header;
    ifinfomsg ifi;
    alignas(4) unsigned char attrs[RTA_SPACE(IFNAMSIZ)];
  } request{};
  const std::size_t name_len = interface.size() + 1;
  rtattr name_attr{};
  name_attr.rta_type = IFLA_IFNAME;
  name_attr.rta_len = static_cast<unsigned short>(RTA_LENGTH(name_len));
  std::memcpy(request.attrs, &name_attr, sizeof name_attr);
  std::memcpy(request.attrs + RTA_LENGTH(0), interface.c_str(), name_len);
  request.header.nlmsg_len =
      static_cast<std::uint32_t>(NLMSG_LENGTH(sizeof(ifinfomsg)) + RTA_SPACE(name_len));
  request.header.nlmsg_type = RTM_GETLINK;
  request.header.nlmsg_flags = NLM_F_REQUEST;
  request.header.nlmsg_seq = 1;
  request.ifi.ifi_family = AF_UNSPEC;
  request.ifi.ifi_index = 0;  // by name (IFLA_IFNAME)

  sockaddr_nl kernel{};
  kernel.nl_family = AF_NETLINK;
  if (sendto(s, &request, request.header.nlmsg_len, 0, reinterpret_cast<sockaddr*>(&kernel),
             sizeof kernel) < 0) {
    const int err = errno;
    throw LinkInfoError("RTM_GETLINK for '" + interface +
                        "': sendto failed: " + std::strerror(err));
  }
  // MSG_PEEK | MSG_TRUNC returns the datagram's full size, so the buffer always fits it.
  const ssize_t size = recv(s, nullptr, 0, MSG_PEEK | MSG_TRUNC);
  if (size < 0) {
    const int err = errno;
    throw LinkInfoError("RTM_GETLINK for '" + interface + "': no reply from the kernel (" +
                        std::strerror(err) + ")");
  }
  std::vector<std::byte> buffer(static_cast<std::size_t>(size));
  const ssize_t n = recv(s, buffer.data(), buffer.size(), 0);
  if (n < 0) {
    const int err = errno;
    throw LinkInfoError("RTM_GETLINK for '" + interface + "': recv failed: " + std::strerror(err));
  }
  buffer.resize(static_cast<std::size_t>(n));
  return parse_link_reply(buffer, interface);
}

std::string link_fix_hint(const std::string& interface, const CanTimingConfig& can) {
  std::ostringstream s;
  s << "set it with: ip link set " << interface << " down && ip link set "
    << interface << " type can bitrate " << can.bitrate;
  if (can.fd) s << " dbitrate " << (can.brs ? can.data_bitrate : can.bitrate) << " fd on";
  s << " && ip link set " << interface << " up; or in systemd-networkd (the .network file that "
    << "matches " << interface << "): [CAN] BitRate=" << can.bitrate;
  if (can.fd) {
    s << " DataBitRate=" << (can.brs ? can.data_bitrate : can.bitrate) << " FDMode=yes";
  }
  s << " (docs/service.md, \"Bit rates\")";
  return s.str();
}

LinkCheck check_link(const LinkInfo& link, const CanTimingConfig& can,
                     const std::string& interface_key) {
  LinkCheck check;
  if (link.kind == "vcan" || link.kind == "vxcan") {
    check.skipped = true;
    check.notes.push_back(interface_key + ": " + link.name + " is a virtual CAN interface (kind " +
                          link.kind + "): no bit timing to check, skipped");
    return check;
  }
  auto mismatch = [&](std::string key, std::string configured, std::string actual,
                      const std::string& what) {
    check.mismatches.push_back(
        LinkMismatch{std::move(key), std::move(configured), std::move(actual), what});
  };
  if (link.kind != "can") {
    const std::string kind = link.kind.empty() ? "none" : link.kind;
    mismatch(interface_key, link.name, "kind " + kind,
             interface_key + ": '" + link.name + "' is not a CAN interface (the kernel reports " +
                 "link kind '" + kind + "'; a CAN controller reports 'can', a virtual bus " +
                 "'vcan') — set " + interface_key +
                 " to a CAN interface (`ip -d link` shows each interface's kind)");
    return check;
  }
  const std::string fix = link_fix_hint(link.name, can);
  if (!link.bittiming || link.bittiming->bitrate == 0) {
    mismatch("can.bitrate", std::to_string(can.bitrate), "not set",
             "can.bitrate: configured " + bit_rate_text(can.bitrate) + ", interface " + link.name +
                 " has no bit rate set — " + fix);
  } else if (static_cast<std::int64_t>(link.bittiming->bitrate) != can.bitrate) {
    mismatch("can.bitrate", std::to_string(can.bitrate), std::to_string(link.bittiming->bitrate),
             "can.bitrate: configured " + bit_rate_text(can.bitrate) + ", interface " + link.name +
                 " runs at " + bit_rate_text(link.bittiming->bitrate) + " — " + fix);
  }
  if (can.fd) {
    if (!link.fd_mode()) {
      mismatch("can.fd", "true", "FD mode off",
               "can.fd: configured true, interface " + link.name +
                   " has CAN FD mode off (it would refuse FD frames) — " + fix +
                   "; or set can.fd: false (classic CAN: check the bus load, stagectl busload)");
    } else if (can.brs) {
      if (!link.data_bittiming || link.data_bittiming->bitrate == 0) {
        mismatch("can.data_bitrate", std::to_string(can.data_bitrate), "not set",
                 "can.data_bitrate: configured " + bit_rate_text(can.data_bitrate) +
                     " (can.brs: true), interface " + link.name + " has no data bit rate set — " +
                     fix);
      } else if (static_cast<std::int64_t>(link.data_bittiming->bitrate) != can.data_bitrate) {
        mismatch("can.data_bitrate", std::to_string(can.data_bitrate),
                 std::to_string(link.data_bittiming->bitrate),
                 "can.data_bitrate: configured " + bit_rate_text(can.data_bitrate) +
                     " (can.brs: true), interface " + link.name + " runs its data phase at " +
                     bit_rate_text(link.data_bittiming->bitrate) + " — " + fix);
      }
    } else {
      check.notes.push_back(interface_key + ": can.brs is false: frames go at the nominal " +
                            "bit rate, " + link.name + "'s data bit rate is not checked");
    }
  } else if (link.fd_mode()) {
    check.notes.push_back(interface_key + ": can.fd is false but " + link.name +
                          " has CAN FD mode on: fine, an FD controller sends and receives "
                          "classic frames (the daemon sends classic frames only)");
  }
  if (link.can_state &&
      (*link.can_state == CAN_STATE_BUS_OFF || *link.can_state == CAN_STATE_STOPPED ||
       *link.can_state == CAN_STATE_ERROR_PASSIVE)) {
    check.notes.push_back(interface_key + ": " + link.name + "'s controller is " +
                          can_controller_state_name(*link.can_state) + " at start-up");
  }
  return check;
}

void verify_can_links(const CanTimingConfig& can, const std::vector<CanLinkUse>& links,
                      const std::function<void(const std::string&)>& note,
                      const std::function<LinkInfo(const std::string&)>& query) {
  std::set<std::string> seen;
  std::vector<std::string> problems;
  for (const CanLinkUse& use : links) {
    if (!seen.insert(use.interface).second) continue;
    LinkInfo info;
    try {
      info = query ? query(use.interface) : query_link_info(use.interface);
    } catch (const LinkInfoError& e) {
      throw LinkInfoError(use.key + ": " + e.what());
    }
    if (note) note(use.key + ": " + info.describe());
    const LinkCheck check = check_link(info, can, use.key);
    if (note) {
      for (const std::string& n : check.notes) note(n);
    }
    for (const LinkMismatch& m : check.mismatches) problems.push_back(m.message);
  }
  if (problems.empty()) return;
  std::string message =
      "the CAN interface does not match the configuration (the daemon checks "
      "bit timing, it never sets it):";
  for (const std::string& p : problems) message += "\n  " + p;
  throw std::invalid_argument(message);
}

}  // namespace stagectl
