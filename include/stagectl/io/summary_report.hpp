#pragma once
// The summary for a person: what a finite run of stagectld or `stagectl sim` prints on a
// terminal instead of its JSON summary (docs/daemon.md, docs/simulation.md). It is made from
// that JSON document itself (summary_json.hpp, daemon_summary_json), so that both say the same
// numbers and the θ names and units are the JSON's. At most kSummaryReportMaxLines lines.
// Not real-time code.

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "stagectl/config/config.hpp"

namespace stagectl {

inline constexpr int kSummaryReportMaxLines = 20;

// What the summary does not hold: the files the run read and wrote.
struct SummaryReportRun {
  std::string program;               // "stagectld", "stagectl sim"
  std::string plant;                 // the plant model's file; empty: none (a real drive)
  std::string profile;               // the profile's file; empty: none (held)
  std::vector<std::string> written;  // files the run wrote (summary, trace, state)
};

// The report, each line ended by '\n':
//   what ran (plant, profile, moves) and on which bus; θ of the learned parameters (or of the
//   non-zero ones without learning) against θ* where the summary has it; the RMS error of the
//   first and last 10 moves in nm and their ratio; the settling peak-to-peak; the fault (or
//   none); the folder(s) the files went to.
// summary: a sim_summary_json or daemon_summary_json document, parsed. Throws
// nlohmann::json::exception when a key it needs is missing (a summary of another schema).
std::string summary_report(const nlohmann::ordered_json& summary, const ControllerConfig& config,
                           const SummaryReportRun& run);

}  // namespace stagectl
