#pragma once
// The running configuration as JSON, the key paths two configurations differ in (for a live
// reload), and the key table of docs/configuration.md: all from the one description of the
// parameters (the *_schema.hpp headers). Start-up and tooling code; never on the loop thread.

#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "stagectl/config/config.hpp"

namespace stagectl {

// Every key of the controller file with its value (unset optional values are null).
nlohmann::json config_to_json(const ControllerConfig& config);
nlohmann::json plant_to_json(const PlantParams& plant);
nlohmann::json profile_to_json(const ProfileSpec& profile);

// The key paths ("feedback.notches[1].pole_damping") whose values differ, in the order of
// config_to_json (alphabetical within each level).
std::vector<std::string> config_diff(const ControllerConfig& a, const ControllerConfig& b);

// The markdown key tables (controller, plant and profile files) that docs/configuration.md
// holds between its "BEGIN KEY TABLE" and "END KEY TABLE" marker comments.
std::string config_key_tables();

// A matrix as the files write it, a list of rows ([[a, b], [c, d]]), in either of nlohmann's
// object flavours (the JSON view sorts keys, the loadable dump keeps the schema's order).
template <class Json>
Json matrix_rows_json(const Eigen::MatrixXd& m) {
  Json rows = Json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    Json row = Json::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace stagectl
