#include "stagectl/can/frame.hpp"

namespace stagectl {

CanErrorInfo decode_error_frame(const CanFrame& frame) noexcept {
  CanErrorInfo info;
  if (!frame.error) return info;
  info.is_error_frame = true;
  info.error_class = frame.id;
  info.bus_off = (frame.id & CanErrorClass::kBusOff) != 0;
  info.restarted = (frame.id & CanErrorClass::kRestarted) != 0;
  if ((frame.id & CanErrorClass::kController) != 0) {
    info.controller_problem = true;
    info.controller_status = frame.length > 1 ? frame.data[1] : std::uint8_t{0};
    info.error_passive = (info.controller_status &
                          (CanControllerStatus::kRxPassive | CanControllerStatus::kTxPassive)) != 0;
  }
  return info;
}

}  // namespace stagectl
