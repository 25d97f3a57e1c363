#pragma once
// The running configuration as a controller file (`stagectl config`): YAML that the loader and
// `stagectl check-config` accept and that reproduces the configuration, written from the one
// description of the parameters (the *_schema.hpp headers). Start-up and tooling code; never on
// the loop thread.

#include <string>
#include <vector>

#include "stagectl/config/config.hpp"

namespace stagectl {

// Every key of the controller file in the schema's order with its value, defaults included,
// in the form the loader reads back (docs/configuration.md, "The running configuration"):
//  - a value its key's range refuses is the loader's own "not given" (feedback.lowpass
//    frequency_hz 0, learning.instruments 0 of a parameter not learned) and is left out; a
//    section that would then miss a required key is left out as a whole;
//  - feedback.pid and learning.model.pid write the keys of the form the file used only;
//  - learning.lowpass_gain is written k×k in the order learning.parameters is written;
//  - learning.adaptation_system lists the systems given, not the integrators the loader fills
//    in for the rest;
//  - unset optional values (learning.model.mass …) are left out.
// Each key path in `changed` gets the comment "# changed by the last reload"; each line of
// `header` becomes a comment line at the top.
std::string config_to_yaml(const ControllerConfig& config,
                           const std::vector<std::string>& changed = {},
                           const std::vector<std::string>& header = {});

}  // namespace stagectl
