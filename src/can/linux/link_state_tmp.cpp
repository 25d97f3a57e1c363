#include "stagectl/can/transport.hpp"
namespace stagectl {
std::string_view link_state_name(LinkState state) {
  switch (state) {
    case LinkState::kOk: return "ok";
    case LinkState::kErrorPassive: return "error_passive";
    case LinkState::kBusOff: return "bus_off";
    case LinkState::kNetDown: return "net_down";
    case LinkState::kNoDevice: return "no_device";
  }
  return "unknown";
}
}  // namespace stagectl
