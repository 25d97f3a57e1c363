// The rtnetlink link query (stagectl/can/linux/link_info.hpp): the parser on hand-built kernel
// replies (a CAN FD controller at 1 Mbit/s / 8 Mbit/s, a classic one, an unconfigured one, a
// vcan, a link without a kind), every truncation and random garbage (a LinkInfoError, never a
// crash or a read past the buffer), the comparison with the configuration and its messages,
// the start-up check over several interfaces, the daemon refusing to start, and the real query
// on this host (a missing interface; "lo", which is no CAN interface).

#include <gtest/gtest.h>
#include <linux/can/netlink.h>
#include <linux/if.h>
#include <linux/if_link.h>
#include <linux/netlink.h>
#include <linux/rtnetlink.h>

#include <cerrno>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "stagectl/can/linux/link_info.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

// Builds netlink messages the way the kernel lays them out (4-byte aligned attributes, nests
// whose length covers their children).
class ReplyBuilder {
 public:
  std::size_t begin_message(std::uint16_t type) {
    const std::size_t at = bytes_.size();
    nlmsghdr h{};
    h.nlmsg_type = type;
    h.nlmsg_seq = 1;
    put(&h, sizeof h);
    return at;
  }
  void end_message(std::size_t at) { set_u32(at, static_cast<std::uint32_t>(bytes_.size() - at)); }
  void ifinfo(int index, unsigned flags) {
    ifinfomsg i{};
    i.ifi_family = AF_UNSPEC;
    i.ifi_index = index;
    i.ifi_flags = flags;
    put(&i, sizeof i);
  }
  std::size_t begin_nest(std::uint16_t type) {
    const std::size_t at = bytes_.size();
    rtattr a{};
    a.rta_type = type;
    put(&a, sizeof a);
    return at;
  }
  void end_nest(std::size_t at) {
    const auto len = static_cast<std::uint16_t>(bytes_.size() - at);
    std::memcpy(bytes_.data() + at, &len, sizeof len);
  }
  void attr(std::uint16_t type, const void* data, std::size_t n) {
    rtattr a{};
    a.rta_type = type;
    a.rta_len = static_cast<std::uint16_t>(sizeof a + n);
    put(&a, sizeof a);
    put(data, n);
  }
  void string_attr(std::uint16_t type, const std::string& s) {
    attr(type, s.c_str(), s.size() + 1);
  }
  template <typename T>
  void value_attr(std::uint16_t type, const T& v) {
    attr(type, &v, sizeof v);
  }
  void error_message(int error) {
    const std::size_t m = begin_message(NLMSG_ERROR);
    nlmsgerr e{};
    e.error = -error;
    put(&e, sizeof e);
    end_message(m);
  }
  std::vector<std::byte>& bytes() { return bytes_; }

 private:
  void put(const void* data, std::size_t n) {
    const auto* p = static_cast<const std::byte*>(data);
    bytes_.insert(bytes_.end(), p, p + n);
    while (bytes_.size() % 4 != 0) bytes_.push_back(std::byte{0});
  }
  void set_u32(std::size_t at, std::uint32_t v) { std::memcpy(bytes_.data() + at, &v, sizeof v); }
  std::vector<std::byte> bytes_;
};

can_bittiming timing(std::uint32_t bitrate, std::uint32_t sample_point) {
  can_bittiming t{};
  t.bitrate = bitrate;
  t.sample_point = sample_point;
  t.tq = 25;
  t.prop_seg = 14;
  t.phase_seg1 = 15;
  t.phase_seg2 = 10;
  t.sjw = 1;
  t.brp = 1;
  return t;
}

struct CanLinkSpec {
  std::string name = "can0";
  std::string kind = "can";
  std::uint32_t bitrate = 1000000;       // 0: no IFLA_CAN_BITTIMING (unconfigured)
  std::uint32_t data_bitrate = 8000000;  // 0: none
  bool fd = true;
  std::uint32_t state = CAN_STATE_ERROR_ACTIVE;
  bool linkinfo = true;
};

// An RTM_NEWLINK as drivers/net/can/dev/netlink.c fills it, with unrelated attributes around
// (the parser must step over them) and NLA_F_NESTED on the nests (newer kernels set it).
std::vector<std::byte> link_reply(const CanLinkSpec& spec, bool with_ack = false) {
  ReplyBuilder b;
  const std::size_t m = b.begin_message(RTM_NEWLINK);
  b.ifinfo(7, IFF_UP | IFF_RUNNING | IFF_NOARP);
  b.string_attr(IFLA_IFNAME, spec.name);
  b.value_attr<std::uint32_t>(IFLA_MTU, spec.fd ? 72 : 16);
  b.value_attr<std::uint8_t>(IFLA_OPERSTATE, IF_OPER_UP);
  if (spec.linkinfo) {
    const std::size_t li = b.begin_nest(IFLA_LINKINFO | NLA_F_NESTED);
    b.string_attr(IFLA_INFO_KIND, spec.kind);
    if (spec.kind == "can") {
      const std::size_t data = b.begin_nest(IFLA_INFO_DATA | NLA_F_NESTED);
      if (spec.bitrate != 0) b.value_attr(IFLA_CAN_BITTIMING, timing(spec.bitrate, 800));
      can_bittiming_const bc{};
      std::strcpy(bc.name, "mcp251xfd");
      b.value_attr(IFLA_CAN_BITTIMING_CONST, bc);
      b.value_attr<std::uint32_t>(IFLA_CAN_CLOCK, 40000000);
      b.value_attr<std::uint32_t>(IFLA_CAN_STATE, spec.state);
      can_ctrlmode cm{};
      cm.mask = 0xffffffff;
      cm.flags = CAN_CTRLMODE_BERR_REPORTING | (spec.fd ? CAN_CTRLMODE_FD : 0u);
      b.value_attr(IFLA_CAN_CTRLMODE, cm);
      b.value_attr<std::uint32_t>(IFLA_CAN_RESTART_MS, 100);
      if (spec.data_bitrate != 0) {
        b.value_attr(IFLA_CAN_DATA_BITTIMING, timing(spec.data_bitrate, 750));
      }
      b.end_nest(data);
    }
    b.end_nest(li);
  }
  b.value_attr<std::uint32_t>(IFLA_TXQLEN, 10);
  b.end_message(m);
  if (with_ack) b.error_message(0);
  return b.bytes();
}

CanTimingConfig fd_config() {
  CanTimingConfig c;
  c.bitrate = 1000000;
  c.data_bitrate = 8000000;
  c.fd = true;
  c.brs = true;
  return c;
}

bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

TEST(LinkInfo, ParsesACanFdLinkAt1MAnd8M) {
  const LinkInfo info = parse_link_reply(link_reply({}), "can0");
  EXPECT_EQ(info.name, "can0");
  EXPECT_EQ(info.index, 7);
  EXPECT_EQ(info.kind, "can");
  EXPECT_EQ(info.operstate_name(), "up");
  ASSERT_TRUE(info.bittiming.has_value());
  EXPECT_EQ(info.bittiming->bitrate, 1000000u);
  EXPECT_EQ(info.bittiming->sample_point, 800u);
  EXPECT_EQ(info.bittiming->phase_seg2, 10u);
  ASSERT_TRUE(info.data_bittiming.has_value());
  EXPECT_EQ(info.data_bittiming->bitrate, 8000000u);
  EXPECT_EQ(info.data_bittiming->sample_point, 750u);
  EXPECT_TRUE(info.fd_mode());
  ASSERT_TRUE(info.can_state.has_value());
  EXPECT_EQ(*info.can_state, static_cast<std::uint32_t>(CanControllerState::kErrorActive));
  EXPECT_TRUE(contains(info.describe(), "bitrate 1000000 sample-point 80.0 %")) << info.describe();
  EXPECT_TRUE(contains(info.describe(), "dbitrate 8000000")) << info.describe();

  const LinkCheck check = check_link(info, fd_config());
  EXPECT_TRUE(check.ok());
  EXPECT_FALSE(check.skipped);
  // An acknowledgement after the link changes nothing.
  EXPECT_EQ(parse_link_reply(link_reply({}, true), "can0").data_bittiming->bitrate, 8000000u);
}

TEST(LinkInfo, BitRateMismatchNamesKeyValuesAndFix) {
  const LinkInfo info = parse_link_reply(link_reply({}), "can0");
  CanTimingConfig c = fd_config();
  c.bitrate = 500000;
  c.data_bitrate = 2000000;
  const LinkCheck check = check_link(info, c);
  ASSERT_EQ(check.mismatches.size(), 2u);
  const LinkMismatch& nominal = check.mismatches[0];
  EXPECT_EQ(nominal.key, "can.bitrate");
  EXPECT_EQ(nominal.configured, "500000");
  EXPECT_EQ(nominal.actual, "1000000");
  EXPECT_TRUE(contains(nominal.message, "configured 500000 bit/s")) << nominal.message;
  EXPECT_TRUE(contains(nominal.message, "runs at 1000000 bit/s")) << nominal.message;
  EXPECT_TRUE(
      contains(nominal.message, "ip link set can0 type can bitrate 500000 dbitrate 2000000 fd on"))
      << nominal.message;
  EXPECT_TRUE(contains(nominal.message, "BitRate=500000 DataBitRate=2000000 FDMode=yes"))
      << nominal.message;
  const LinkMismatch& data = check.mismatches[1];
  EXPECT_EQ(data.key, "can.data_bitrate");
  EXPECT_EQ(data.configured, "2000000");
  EXPECT_EQ(data.actual, "8000000");

  // Without the bit-rate switch the data phase runs at the nominal rate: not checked.
  c = fd_config();
  c.data_bitrate = 5000000;
  c.brs = false;
  const LinkCheck no_brs = check_link(info, c);
  EXPECT_TRUE(no_brs.ok());
  ASSERT_EQ(no_brs.notes.size(), 1u);
  EXPECT_TRUE(contains(no_brs.notes[0], "can.brs is false")) << no_brs.notes[0];
  c.brs = true;
  EXPECT_EQ(check_link(info, c).mismatches.at(0).key, "can.data_bitrate");
}

TEST(LinkInfo, ClassicLinkAndFdConfiguration) {
  CanLinkSpec spec;
  spec.bitrate = 500000;
  spec.data_bitrate = 0;
  spec.fd = false;
  const LinkInfo info = parse_link_reply(link_reply(spec), "can0");
  EXPECT_FALSE(info.fd_mode());
  EXPECT_FALSE(info.data_bittiming.has_value());

  CanTimingConfig c = fd_config();
  c.bitrate = 500000;
  const LinkCheck fd = check_link(info, c);
  ASSERT_EQ(fd.mismatches.size(), 1u);
  EXPECT_EQ(fd.mismatches[0].key, "can.fd");
  EXPECT_EQ(fd.mismatches[0].configured, "true");
  EXPECT_TRUE(contains(fd.mismatches[0].message, "fd on")) << fd.mismatches[0].message;
  EXPECT_TRUE(contains(fd.mismatches[0].message, "can.fd: false")) << fd.mismatches[0].message;

  c.fd = false;
  const LinkCheck classic = check_link(info, c);
  EXPECT_TRUE(classic.ok());
  EXPECT_TRUE(classic.notes.empty());
  // The classic fix says nothing about FD.
  EXPECT_FALSE(contains(link_fix_hint("can0", c), "fd on"));
  EXPECT_TRUE(contains(link_fix_hint("can0", c), "[CAN] BitRate=500000"));
}

TEST(LinkInfo, FdControllerWithClassicConfigurationIsFineButSaysSo) {
  const LinkInfo info = parse_link_reply(link_reply({}), "can0");
  CanTimingConfig c = fd_config();
  c.fd = false;
  const LinkCheck check = check_link(info, c);
  EXPECT_TRUE(check.ok());
  ASSERT_EQ(check.notes.size(), 1u);
  EXPECT_TRUE(contains(check.notes[0], "FD mode on")) << check.notes[0];
  // ... but the nominal rate still must match.
  c.bitrate = 250000;
  EXPECT_EQ(check_link(info, c).mismatches.size(), 1u);
}

TEST(LinkInfo, UnconfiguredCanLinkHasNoBitRate) {
  CanLinkSpec spec;
  spec.bitrate = 0;
  spec.data_bitrate = 0;
  spec.state = CAN_STATE_STOPPED;
  const LinkInfo info = parse_link_reply(link_reply(spec), "can0");
  EXPECT_FALSE(info.bittiming.has_value());
  const LinkCheck check = check_link(info, fd_config());
  ASSERT_EQ(check.mismatches.size(), 2u);
  EXPECT_EQ(check.mismatches[0].key, "can.bitrate");
  EXPECT_EQ(check.mismatches[0].actual, "not set");
  EXPECT_EQ(check.mismatches[1].key, "can.data_bitrate");
  ASSERT_EQ(check.notes.size(), 1u);
  EXPECT_TRUE(contains(check.notes[0], "stopped")) << check.notes[0];
}

TEST(LinkInfo, VcanIsSkipped) {
  CanLinkSpec spec;
  spec.name = "vcan0";
  spec.kind = "vcan";
  const LinkInfo info = parse_link_reply(link_reply(spec), "vcan0");
  EXPECT_EQ(info.kind, "vcan");
  EXPECT_FALSE(info.bittiming.has_value());
  CanTimingConfig c = fd_config();
  c.bitrate = 123;  // would never match a real controller
  const LinkCheck check = check_link(info, c, "can.rx_interface");
  EXPECT_TRUE(check.skipped);
  EXPECT_TRUE(check.ok());
  ASSERT_EQ(check.notes.size(), 1u);
  EXPECT_TRUE(contains(check.notes[0], "can.rx_interface: vcan0 is a virtual CAN interface"))
      << check.notes[0];
  EXPECT_TRUE(contains(check.notes[0], "skipped")) << check.notes[0];
}

TEST(LinkInfo, OtherKindsAreRefused) {
  for (const std::string kind : {"", "veth", "ifb"}) {
    CanLinkSpec spec;
    spec.name = "eth1";
    spec.kind = kind;
    spec.linkinfo = !kind.empty();
    const LinkInfo info = parse_link_reply(link_reply(spec), "eth1");
    EXPECT_EQ(info.kind, kind);
    const LinkCheck check = check_link(info, fd_config(), "can.tx_interface");
    ASSERT_EQ(check.mismatches.size(), 1u) << kind;
    EXPECT_EQ(check.mismatches[0].key, "can.tx_interface");
    EXPECT_EQ(check.mismatches[0].configured, "eth1");
    EXPECT_EQ(check.mismatches[0].actual, "kind " + (kind.empty() ? std::string("none") : kind));
    EXPECT_TRUE(contains(check.mismatches[0].message, "is not a CAN interface"))
        << check.mismatches[0].message;
  }
}

TEST(LinkInfo, ErrorRepliesAreClearErrors) {
  ReplyBuilder b;
  b.error_message(ENODEV);
  try {
    parse_link_reply(b.bytes(), "can7");
    FAIL();
  } catch (const LinkInfoError& e) {
    EXPECT_TRUE(contains(e.what(), "no network interface named 'can7'")) << e.what();
  }
  ReplyBuilder p;
  p.error_message(EPERM);
  EXPECT_THROW(parse_link_reply(p.bytes(), "can0"), LinkInfoError);
  ReplyBuilder ack;
  ack.error_message(0);  // an acknowledgement alone: no link
  try {
    parse_link_reply(ack.bytes(), "can0");
    FAIL();
  } catch (const LinkInfoError& e) {
    EXPECT_TRUE(contains(e.what(), "no RTM_NEWLINK")) << e.what();
  }
  EXPECT_THROW(parse_link_reply({}, "can0"), LinkInfoError);
}

// Every proper prefix of a reply is a truncated reply: each one is refused (the message length
// no longer fits), none is read past its end.
TEST(LinkInfo, EveryTruncationIsRefused) {
  const std::vector<std::byte> full = link_reply({});
  for (std::size_t n = 0; n < full.size(); ++n) {
    const std::vector<std::byte> cut(full.begin(), full.begin() + static_cast<std::ptrdiff_t>(n));
    EXPECT_THROW(parse_link_reply(cut, "can0"), LinkInfoError) << n << " of " << full.size();
  }
}

// Attribute lengths that lie, inside a message whose own length is right.
TEST(LinkInfo, CorruptAttributesAreRefused) {
  const std::vector<std::byte> full = link_reply({});
  // Find IFLA_CAN_BITTIMING's header (type 1, length 36) inside IFLA_INFO_DATA.
  std::size_t at = 0;
  for (std::size_t i = 0; i + 4 <= full.size(); i += 4) {
    std::uint16_t len = 0;
    std::uint16_t type = 0;
    std::memcpy(&len, full.data() + i, 2);
    std::memcpy(&type, full.data() + i + 2, 2);
    if (type == IFLA_CAN_BITTIMING && len == RTA_LENGTH(sizeof(can_bittiming))) {
      at = i;
      break;
    }
  }
  ASSERT_NE(at, 0u);
  {
    std::vector<std::byte> bad = full;
    const std::uint16_t huge = 4000;
    std::memcpy(bad.data() + at, &huge, 2);
    try {
      parse_link_reply(bad, "can0");
      FAIL();
    } catch (const LinkInfoError& e) {
      EXPECT_TRUE(contains(e.what(), "truncated or corrupt")) << e.what();
      EXPECT_TRUE(contains(e.what(), "claims 4000 bytes")) << e.what();
    }
  }
  {
    std::vector<std::byte> bad = full;
    const std::uint16_t short_len = RTA_LENGTH(8);  // a bit timing of 8 bytes
    std::memcpy(bad.data() + at, &short_len, 2);
    try {
      parse_link_reply(bad, "can0");
      FAIL();
    } catch (const LinkInfoError& e) {
      EXPECT_TRUE(contains(e.what(), "IFLA_CAN_BITTIMING")) << e.what();
      EXPECT_TRUE(contains(e.what(), "expected 32")) << e.what();
    }
  }
  {
    std::vector<std::byte> bad = full;
    const std::uint16_t zero = 2;  // shorter than an attribute header
    std::memcpy(bad.data() + at, &zero, 2);
    EXPECT_THROW(parse_link_reply(bad, "can0"), LinkInfoError);
  }
}

// Random bytes, and a valid reply with random bytes flipped: a LinkInfo or a LinkInfoError,
// nothing else (run under -DSTAGECTL_SANITIZE=address to see that nothing reads out of bounds).
TEST(LinkInfo, GarbageNeverCrashes) {
  std::mt19937 rng(12345);
  std::uniform_int_distribution<int> byte(0, 255);
  int refused = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<std::byte> junk(static_cast<std::size_t>(trial % 300));
    for (auto& b : junk) b = static_cast<std::byte>(byte(rng));
    try {
      parse_link_reply(junk, "can0");
    } catch (const LinkInfoError&) {
      ++refused;
    }
  }
  EXPECT_GT(refused, 1900);  // random bytes almost never form a valid RTM_NEWLINK
  const std::vector<std::byte> full = link_reply({});
  std::uniform_int_distribution<std::size_t> where(0, full.size() - 1);
  for (int trial = 0; trial < 5000; ++trial) {
    std::vector<std::byte> bad = full;
    for (int k = 0; k < 3; ++k) bad[where(rng)] = static_cast<std::byte>(byte(rng));
    try {
      parse_link_reply(bad, "can0");
    } catch (const LinkInfoError&) {
    }
  }
}

TEST(LinkInfo, VerifyChecksEachInterfaceOnceAndListsEveryMismatch) {
  int queries = 0;
  auto query = [&](const std::string& name) {
    ++queries;
    CanLinkSpec spec;
    spec.name = name;
    if (name == "can1") spec.bitrate = 500000;
    return parse_link_reply(link_reply(spec), name);
  };
  std::vector<std::string> notes;
  auto note = [&](const std::string& line) { notes.push_back(line); };
  // One interface for both directions: queried once, fine.
  verify_can_links(fd_config(), {{"can.interface", "can0"}, {"can.interface", "can0"}}, note,
                   query);
  EXPECT_EQ(queries, 1);
  ASSERT_FALSE(notes.empty());
  EXPECT_TRUE(contains(notes[0], "can.interface: can0: kind can")) << notes[0];
  // Two buses, the rx one at the wrong rate.
  try {
    verify_can_links(fd_config(), {{"can.tx_interface", "can0"}, {"can.rx_interface", "can1"}},
                     note, query);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(),
                         "can.bitrate: configured 1000000 bit/s, interface can1 runs "
                         "at 500000 bit/s"))
        << e.what();
    EXPECT_TRUE(contains(e.what(), "ip link set can1")) << e.what();
    EXPECT_FALSE(contains(e.what(), "interface can0 ")) << e.what();
  }
  EXPECT_EQ(queries, 3);
  // A failed query names the key that chose the interface.
  auto missing = [](const std::string& name) -> LinkInfo {
    throw LinkInfoError("no network interface named '" + name + "'");
  };
  try {
    verify_can_links(fd_config(), {{"can.tx_interface", "can9"}}, note, missing);
    FAIL();
  } catch (const LinkInfoError& e) {
    EXPECT_TRUE(contains(e.what(), "can.tx_interface: no network interface named 'can9'"))
        << e.what();
  }
}

// The real query on this host: rtnetlink works even where AF_CAN does not.
TEST(LinkInfoHost, MissingInterfaceIsAClearError) {
  try {
    query_link_info("stagectl-none0");
    FAIL();
  } catch (const LinkInfoError& e) {
    EXPECT_TRUE(contains(e.what(), "no network interface named 'stagectl-none0'")) << e.what();
  }
  EXPECT_THROW(query_link_info(""), LinkInfoError);
  EXPECT_THROW(query_link_info("a-name-far-too-long-for-ifnamsiz"), LinkInfoError);
}

TEST(LinkInfoHost, LoopbackHasNoKindAndIsRefused) {
  const LinkInfo lo = query_link_info("lo");
  EXPECT_EQ(lo.name, "lo");
  EXPECT_GT(lo.index, 0);
  EXPECT_EQ(lo.kind, "");
  EXPECT_TRUE((lo.flags & IFF_LOOPBACK) != 0);
  const LinkCheck check = check_link(lo, fd_config());
  ASSERT_EQ(check.mismatches.size(), 1u);
  EXPECT_EQ(check.mismatches[0].key, "can.interface");
  EXPECT_TRUE(contains(check.mismatches[0].message, "'lo' is not a CAN interface"))
      << check.mismatches[0].message;
}

// The daemon checks before it opens a socket: on "lo" it refuses with the check's message (on
// this host, which has no AF_CAN, the socket would fail otherwise with another message).
TEST(LinkInfoDaemon, RefusesToStartOnAnInterfaceThatIsNotCan) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.can.interface = "lo";
  try {
    Daemon daemon(o);
    FAIL() << "the daemon started on lo";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "can.interface: 'lo' is not a CAN interface")) << e.what();
  }
}

TEST(LinkInfoDaemon, RefusesToStartOnABitRateMismatchOfEitherBus) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.can.interface = "can0";
  o.config.can.rx_interface = "can1";
  std::vector<std::string> asked;
  o.link_query = [&](const std::string& name) {
    asked.push_back(name);
    CanLinkSpec spec;
    spec.name = name;
    if (name == "can0") spec.data_bitrate = 5000000;
    return parse_link_reply(link_reply(spec), name);
  };
  try {
    Daemon daemon(o);
    FAIL() << "the daemon started";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(contains(e.what(), "can.data_bitrate: configured 8000000 bit/s")) << e.what();
    EXPECT_TRUE(contains(e.what(), "interface can0 runs its data phase at 5000000")) << e.what();
  }
  EXPECT_EQ(asked, (std::vector<std::string>{"can0", "can1"}));
}

}  // namespace
}  // namespace stagectl
