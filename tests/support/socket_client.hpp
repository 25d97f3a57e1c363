#pragma once
// What the runtime tests that drive an in-process daemon over its control socket share: one
// request and its parsed reply, waiting for a condition, and a trace CSV line's cells.

#include <chrono>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/control_protocol.hpp"
#include "stagectl/os/control_socket.hpp"

namespace stagectl::test {

// One request and its reply. The 30 s reply timeout is for a loaded machine under the
// sanitizers (a reload there took 5.5 s).
inline nlohmann::json control_call(const std::string& socket, const std::string& cmd,
                                   const nlohmann::json& args = nlohmann::json::object()) {
  static int id = 0;
  using namespace std::chrono_literals;
  return nlohmann::json::parse(control_request(
      socket, format_control_request(++id, cmd, nlohmann::ordered_json(args)), 30000ms));
}

// Polls `condition` every millisecond; false when it did not hold within `timeout`.
template <typename F>
bool wait_until(F condition, std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
  const auto t0 = std::chrono::steady_clock::now();
  while (!condition()) {
    if (std::chrono::steady_clock::now() - t0 > timeout) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

// The comma-separated cells of one CSV line (the traces quote nothing).
inline std::vector<std::string> csv_cells(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  return out;
}

}  // namespace stagectl::test
