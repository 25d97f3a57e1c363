// The client's reading of control.socket alone (io/config_socket.hpp): a file broken elsewhere
// (a bad value, an unknown key, a wrong type) still gives the socket; the default when the file
// has none; a file that is not YAML, not a mapping, or whose control.socket is not a usable
// string is an error naming the file, the position and the key.

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include "stagectl/config/config.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_socket.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "/" + name + "-" + std::to_string(getpid());
  std::ofstream(path) << text;
  return path;
}

std::string error_of(const std::string& path) {
  try {
    read_control_socket(path);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(ConfigSocket, AFileBrokenElsewhereStillGivesItsSocket) {
  const std::string path = write_file("broken.yaml",
                                      "feedback:\n"
                                      "  pid: {kp: -3, ki: 1, kd: 1}\n"
                                      "feedbak: {typo: 1}\n"
                                      "loop: {rate_hz: fast}\n"
                                      "control: {socket: /tmp/x/control.sock, group: nobody}\n");
  EXPECT_THROW(load_controller_config(path), ConfigError);  // the whole file does not load
  EXPECT_EQ(read_control_socket(path), "/tmp/x/control.sock");
}

TEST(ConfigSocket, TheDefaultWhenTheFileHasNone) {
  EXPECT_EQ(read_control_socket(write_file("none.yaml", "loop: {rate_hz: 10000}\n")),
            ControlParams{}.socket);
  EXPECT_EQ(read_control_socket(write_file("group.yaml", "control: {group: stagectl}\n")),
            ControlParams{}.socket);
  // The repository's demo names its own, as the daemon reads it.
  EXPECT_EQ(read_control_socket(test::source("config/demo.yaml")),
            load_controller_config(test::source("config/demo.yaml")).control.socket);
}

TEST(ConfigSocket, WhatCannotGiveASocketIsAnErrorThatSaysWhere) {
  const std::string garbage = write_file("garbage.yaml", "control: {socket: [\n");
  EXPECT_NE(error_of(garbage).find(garbage + ":"), std::string::npos) << error_of(garbage);
  EXPECT_NE(error_of(garbage).find("malformed YAML"), std::string::npos) << error_of(garbage);
  const std::string scalar = write_file("scalar.yaml", "just a line of text\n");
  EXPECT_NE(error_of(scalar).find("not one"), std::string::npos) << error_of(scalar);
  const std::string list = write_file("list.yaml", "control: {socket: [a, b]}\n");
  EXPECT_NE(error_of(list).find(list + ":1:19: control.socket: must be a string"),
            std::string::npos)
      << error_of(list);
  const std::string section = write_file("section.yaml", "control: /tmp/s.sock\n");
  EXPECT_NE(error_of(section).find("control: must be a mapping"), std::string::npos)
      << error_of(section);
  const std::string empty = write_file("empty.yaml", "control: {socket: \"\"}\n");
  EXPECT_NE(error_of(empty).find("without a control socket"), std::string::npos) << error_of(empty);
  const std::string missing = ::testing::TempDir() + "/no-such-config.yaml";
  EXPECT_NE(error_of(missing).find(missing + ": cannot open"), std::string::npos)
      << error_of(missing);
}

}  // namespace
}  // namespace stagectl
