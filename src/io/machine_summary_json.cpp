#include "stagectl/io/machine_summary_json.hpp"

#include <nlohmann/json.hpp>

#include "stagectl/io/summary_json.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {

std::string machine_sim_summary_json(const MachineSimResult& r, const MachineConfig& machine,
                                     double wall_s) {
  using Json = nlohmann::ordered_json;
  const ControllerConfig first = axis_config(machine, 0);
  Json j = summary_header_json(first, r.simulated_s, wall_s);
  j["config"] = machine.source;
  const Json header = j;
  Json axes = Json::object();
  for (std::size_t i = 0; i < r.axes.size(); ++i) {
    Json axis = Json::parse(sim_summary_json(r.axes[i], axis_config(machine, i), wall_s));
    for (const auto& item : header.items()) axis.erase(item.key());
    axes[r.axis_names[i]] = std::move(axis);
  }
  j["axes"] = std::move(axes);
  j["stop_reason"] = run_end_name(r.run_end);
  const SafetyCause cause = r.fault.latch.cause;
  j["safety"] = {{"state", r.fault.any() ? "safe" : "operational"},
                 {"axis", r.fault.any() ? Json(r.axis_names[r.fault.axis]) : Json(nullptr)},
                 {"cause", safety_cause_name(cause)},
                 {"trip_cycle", r.fault.latch.cycle},
                 {"trip_value", r.fault.latch.value},
                 {"trip_value_unit", safety_cause_unit(cause)},
                 {"category", static_cast<int>(stop_category(cause))}};
  return j.dump(2);
}

}  // namespace stagectl
