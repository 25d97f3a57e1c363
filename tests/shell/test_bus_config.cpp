// The bus-load budget at loading and in check-config (docs/bus.md): a bus over 100 % of the
// loop period in the worst case is refused at the key naming it, with every key the load
// depends on and the numbers; over 70 % check-config warns; the interface keys of the two
// directions are checked like can.interface.

#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_report.hpp"

namespace stagectl {
namespace {

// The smallest controller the loader accepts (the experimental paper's PID form) at 10 kHz;
// the can line is the test's.
std::string controller(const std::string& can_line) {
  return "loop: {rate_hz: 10000}\n"
         "trajectory: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}\n"
         "feedback:\n"
         "  pid: {kp: 5.0e5, wd_hz: 33, wi_hz: 10}\n"
         "  lowpass: {frequency_hz: 250}\n"
         "  force_limit: 300\n"
         "feedforward: {mass: 4.08}\n" +
         can_line + "\n";
}

// "c.yaml:<line>:<col>: " of the first `needle` in `text`, 1-based.
std::string at(const std::string& text, const std::string& needle) {
  const std::size_t pos = text.find(needle);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << needle << "' not in the text";
  if (pos == std::string::npos) return "?";
  std::size_t line = 1, line_start = 0;
  for (std::size_t i = 0; i < pos; ++i) {
    if (text[i] == '\n') ++line, line_start = i + 1;
  }
  return "c.yaml:" + std::to_string(line) + ":" + std::to_string(pos - line_start + 1) + ": ";
}

std::string load_error(const std::string& text) {
  try {
    parse_controller_config(text, "c.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  ADD_FAILURE() << "accepted:\n" << text;
  return {};
}

void expect_parts(const std::string& message, std::initializer_list<const char*> parts) {
  for (const char* part : parts) {
    EXPECT_NE(message.find(part), std::string::npos) << "'" << part << "' not in: " << message;
  }
}

TEST(BusConfig, ClassicCanAtTenKilohertzIsRefused) {
  // fd: false, bitrate: 125000 at 10 kHz: 2 · 111 bits / 125 kbit/s = 1776 % of each cycle,
  // 2 · 135 bits worst case = 2160 %.
  const std::string t = controller("can: {interface: can0, fd: false, bitrate: 125000}");
  const std::string e = load_error(t);
  EXPECT_EQ(e.rfind(at(t, "can0") + "can.interface: bus can0", 0), 0u) << e;
  expect_parts(e, {"2160 %", "1776 %", "can.fd false", "can.brs true", "can.bitrate 125000",
                   "can.data_bitrate 8000000", "loop.rate_hz 10000", "100 us"});
  // At 1 Mbit/s still over 200 %: classic CAN cannot carry the two frames at 10 kHz.
  const std::string fast = controller("can: {interface: can0, fd: false, bitrate: 1000000}");
  expect_parts(load_error(fast), {"270 %", "222 %"});
}

TEST(BusConfig, FdAtOneAndFiveMegabitIsRefusedInTheWorstCase) {
  // 98.4 % without stuffing, 113.2 % with: the worst case decides.
  const std::string t = controller("can: {interface: can0, data_bitrate: 5000000}");
  expect_parts(load_error(t), {"113.2 %", "98.4 %", "can.data_bitrate 5000000"});
  // The same rates carry the frames on two buses (56.6 % each).
  EXPECT_NO_THROW(parse_controller_config(
      controller("can: {interface: can0, data_bitrate: 5000000, rx_interface: can1}"), "c.yaml"));
}

TEST(BusConfig, TheOverloadedBusOfTwoIsNamed) {
  // Without the bit-rate switch an 8-byte CAN FD frame is 147 bits at 1 Mbit/s in the worst
  // case, 147 % of a cycle on its own bus: the first bus checked, the encoder frames' can1
  // (can.rx_interface), is named.
  const std::string t = controller("can: {interface: can0, brs: false, rx_interface: can1}");
  const std::string e = load_error(t);
  EXPECT_EQ(e.rfind(at(t, "can1") + "can.rx_interface: bus can1", 0), 0u) << e;
  expect_parts(e, {"147 %", "can.brs false"});
}

TEST(BusConfig, InterfacesOfTheTwoDirectionsAreChecked) {
  const std::string long_name =
      controller("can: {interface: can0, tx_interface: can0123456789abc}");
  const std::string e = load_error(long_name);
  EXPECT_EQ(e.rfind(at(long_name, "can0123456789abc") + "can.tx_interface: must be empty", 0), 0u)
      << e;
  const std::string mixed = controller("can: {interface: virtual, rx_interface: can1}");
  const std::string m = load_error(mixed);
  EXPECT_EQ(m.rfind(at(mixed, "can1") + "can.rx_interface: mixes the in-process bus", 0), 0u) << m;
  const std::string mixed2 = controller("can: {interface: can0, tx_interface: virtual}");
  expect_parts(load_error(mixed2), {"can.tx_interface: mixes the in-process bus"});
  // A second in-process bus belongs to the in-process set-up, and is no can.interface itself.
  const std::string mixed3 = controller("can: {interface: can0, rx_interface: virtual1}");
  expect_parts(load_error(mixed3), {"can.rx_interface: mixes the in-process bus"});
  const std::string second = controller("can: {interface: virtual2}");
  EXPECT_EQ(load_error(second).rfind(at(second, "virtual2") + "can.interface: is 'virtual2', a "
                                                              "second in-process bus",
                                     0),
            0u)
      << load_error(second);
  // Fifteen characters, virtual both ways, and an in-process bus per direction are fine.
  EXPECT_NO_THROW(parse_controller_config(
      controller("can: {interface: can0, tx_interface: can0123456789ab}"), "c.yaml"));
  EXPECT_NO_THROW(parse_controller_config(
      controller("can: {interface: virtual, tx_interface: virtual}"), "c.yaml"));
  EXPECT_NO_THROW(parse_controller_config(
      controller("can: {interface: virtual, tx_interface: virtual1}"), "c.yaml"));
  // "virtualx" is no in-process bus: a network interface's name, which virtual cannot reach.
  expect_parts(load_error(controller("can: {interface: virtual, tx_interface: virtualx}")),
               {"can.tx_interface: mixes the in-process bus"});
}

std::string write(const std::string& name, const std::string& text) {
  const std::string path = std::string(STAGECTL_BINARY_DIR) + "/" + name;
  std::ofstream(path) << text;
  return path;
}

TEST(BusConfig, CheckConfigWarnsAboveSeventyPercent) {
  // The defaults, CAN FD at 1/8 Mbit/s: 96.25 % worst case on one bus.
  const std::string t = controller("can: {interface: can0}");
  const ConfigCheckReport r = check_config_file(write("bus_warn.yaml", t));
  EXPECT_EQ(r.exit_code(), 1);
  ASSERT_EQ(r.diagnostics.size(), 1u);
  const std::string& m = r.diagnostics[0].message;
  EXPECT_NE(m.find("bus_warn.yaml:8:18: can.interface: bus can0"), std::string::npos) << m;
  expect_parts(m, {"96.25 %", "84 %", "48.125 us", "above 70 %"});
  // One frame per bus: 48.1 % each, no warning.
  const ConfigCheckReport two = check_config_file(
      write("bus_two.yaml", controller("can: {interface: can0, tx_interface: can1}")));
  EXPECT_EQ(two.exit_code(), 0) << (two.diagnostics.empty() ? "" : two.diagnostics[0].message);
  // The in-process buses are budgeted as the buses they stand for: one warns, two do not.
  EXPECT_EQ(check_config_file(write("bus_virtual.yaml", controller("can: {interface: virtual}")))
                .exit_code(),
            1);
  const ConfigCheckReport virtual_two = check_config_file(write(
      "bus_virtual_two.yaml", controller("can: {interface: virtual, tx_interface: virtual1}")));
  EXPECT_EQ(virtual_two.exit_code(), 0)
      << (virtual_two.diagnostics.empty() ? "" : virtual_two.diagnostics[0].message);
}

}  // namespace
}  // namespace stagectl
