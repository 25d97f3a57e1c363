#include "stagectl/io/prometheus.hpp"

#include <cmath>
#include <cstdio>

namespace stagectl {

std::string PrometheusWriter::escape_label_value(std::string_view value) {
  std::string out;
  out.reserve(value.size());
  for (const char c : value) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string PrometheusWriter::escape_help(std::string_view help) {
  std::string out;
  for (const char c : help) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string PrometheusWriter::sanitize_name(std::string_view name) {
  std::string out;
  // A name may not be empty or begin with a digit: a leading '_' goes first, so the name is
  // built by appending only (out.insert(0, "_") trips GCC 12's bogus -Wrestrict at -O3, GCC
  // bug 105329).
  if (name.empty() || (name[0] >= '0' && name[0] <= '9')) out += '_';
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == ':';
    out += ok ? c : '_';
  }
  return out;
}

std::string PrometheusWriter::format_value(double value) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "+Inf" : "-Inf";
  char buf[40];
  // Counters up to 2^53 print as integers; everything else round-trips.
  if (value == std::floor(value) && std::fabs(value) < 9007199254740992.0) {
    std::snprintf(buf, sizeof buf, "%.0f", value);
  } else {
    std::snprintf(buf, sizeof buf, "%.17g", value);
  }
  return buf;
}

void PrometheusWriter::family(const std::string& full, std::string_view help,
                              std::string_view type) {
  if (!families_.insert(full).second) return;
  text_ += "# HELP " + full + " " + escape_help(help) + "\n";
  text_ += "# TYPE " + full + " " + std::string(type) + "\n";
}

void PrometheusWriter::sample(const std::string& full, const PrometheusLabels& labels,
                              double value) {
  text_ += full;
  if (!labels.empty()) {
    text_ += '{';
    bool first = true;
    for (const auto& [key, v] : labels) {
      if (!first) text_ += ',';
      first = false;
      text_ += sanitize_name(key) + "=\"" + escape_label_value(v) + "\"";
    }
    text_ += '}';
  }
  text_ += ' ' + format_value(value) + '\n';
}

void PrometheusWriter::counter(std::string_view name, std::string_view help, double value,
                               const PrometheusLabels& labels) {
  const std::string full = prefix_ + sanitize_name(name) + "_total";
  family(full, help, "counter");
  sample(full, labels, value);
}

void PrometheusWriter::gauge(std::string_view name, std::string_view help, double value,
                             const PrometheusLabels& labels) {
  const std::string full = prefix_ + sanitize_name(name);
  family(full, help, "gauge");
  sample(full, labels, value);
}

void PrometheusWriter::summary(std::string_view name, std::string_view help,
                               const HistogramSummary& s, double scale,
                               const PrometheusLabels& labels) {
  const std::string full = prefix_ + sanitize_name(name);
  family(full, help, "summary");
  const std::pair<const char*, double> quantiles[] = {
      {"0.5", s.p50}, {"0.99", s.p99}, {"0.999", s.p999}};
  for (const auto& [q, v] : quantiles) {
    PrometheusLabels l = labels;
    l.emplace_back("quantile", q);
    sample(full, l, v * scale);
  }
  sample(full + "_sum", labels, s.mean * static_cast<double>(s.count) * scale);
  sample(full + "_count", labels, static_cast<double>(s.count));
  const std::string max = full + "_max";
  family(max, std::string(help) + " (largest seen)", "gauge");
  sample(max, labels, s.max * scale);
}

}  // namespace stagectl
