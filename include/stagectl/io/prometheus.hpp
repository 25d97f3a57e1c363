#pragma once
// The Prometheus text exposition format (version 0.0.4), as node_exporter's textfile
// collector and a /metrics scrape read it: "# HELP", "# TYPE", then `name{labels} value`
// lines. The daemon composes its metrics from its counter tables with this writer
// (runtime/daemon_control.cpp; docs/control.md lists them).
// Thread contract: a plain value type; one thread at a time. Allocates (never the RT thread).

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "stagectl/concurrency/histogram.hpp"

namespace stagectl {

using PrometheusLabels = std::vector<std::pair<std::string, std::string>>;

class PrometheusWriter {
 public:
  // `prefix` starts every name ("stagectl_"); `constant` labels go first on every sample (the
  // daemon's stage label: two stages' textfiles give distinct series).
  explicit PrometheusWriter(std::string prefix = "stagectl_", PrometheusLabels constant = {})
      : prefix_(std::move(prefix)), constant_(std::move(constant)) {}

  // A counter: the name gets "_total". Each family's HELP and TYPE is written once, before its
  // first sample; samples of one family must be written together (the format requires it).
  void counter(std::string_view name, std::string_view help, double value,
               const PrometheusLabels& labels = {});
  void gauge(std::string_view name, std::string_view help, double value,
             const PrometheusLabels& labels = {});
  // A LogHistogram as a Prometheus histogram: cumulative `_bucket{le=...}` counts at every
  // `bins_per_bucket`-th bin edge (from the lowest, lo), `le="+Inf"`, `_sum` and `_count`,
  // values scaled by `scale` (1e-9 turns ns into the base unit s). The buckets are read once,
  // so they rise monotonically and +Inf equals _count even while the loop records.
  void histogram(std::string_view name, std::string_view help, const LogHistogram& h,
                 double scale = 1.0, std::size_t bins_per_bucket = 1,
                 const PrometheusLabels& labels = {});

  const std::string& text() const { return text_; }

  // Escaping, as the format defines it: a label value escapes \, " and newline; a HELP text
  // \ and newline. A name keeps [a-zA-Z0-9_:] (others become '_'; no leading digit).
  static std::string escape_label_value(std::string_view value);
  static std::string escape_help(std::string_view help);
  static std::string sanitize_name(std::string_view name);
  // A sample value: integers exactly, others with 17 significant digits, NaN, +Inf, -Inf.
  static std::string format_value(double value);

 private:
  void family(const std::string& full, std::string_view help, std::string_view type);
  void sample(const std::string& full, const PrometheusLabels& labels, double value);
  std::string prefix_;
  PrometheusLabels constant_;
  std::string text_;
  std::set<std::string> families_;
};

}  // namespace stagectl
