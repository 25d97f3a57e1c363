#include "stagectl/io/prometheus.hpp"

#include <array>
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
  if (!labels.empty() || !constant_.empty()) {
    text_ += '{';
    bool first = true;
    const std::array<const PrometheusLabels*, 2> lists{&constant_, &labels};
    for (const PrometheusLabels* list : lists) {
      for (const auto& [key, v] : *list) {
        if (!first) text_ += ',';
        first = false;
        text_ += sanitize_name(key) + "=\"" + escape_label_value(v) + "\"";
      }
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

void PrometheusWriter::histogram(std::string_view name, std::string_view help,
                                 const LogHistogram& h, double scale, std::size_t bins_per_bucket,
                                 const PrometheusLabels& labels) {
  const std::string full = prefix_ + sanitize_name(name);
  family(full, help, "histogram");
  bins_per_bucket = bins_per_bucket == 0 ? 1 : bins_per_bucket;
  // One read of each bin; the bucket at an edge counts every bin up to it (the underflow bin's
  // edge is lo, the overflow bin's +Inf).
  std::uint64_t cumulative = 0;
  const std::size_t overflow = h.bin_count() - 1;
  for (std::size_t i = 0; i < overflow; ++i) {
    cumulative += h.bin_value(i);
    if (i % bins_per_bucket != 0) continue;
    char le[32];
    std::snprintf(le, sizeof le, "%.4g", h.upper_edge(i) * scale);
    PrometheusLabels l = labels;
    l.emplace_back("le", le);
    sample(full + "_bucket", l, static_cast<double>(cumulative));
  }
  cumulative += h.bin_value(overflow);
  PrometheusLabels inf = labels;
  inf.emplace_back("le", "+Inf");
  sample(full + "_bucket", inf, static_cast<double>(cumulative));
  sample(full + "_sum", labels, h.sum() * scale);
  sample(full + "_count", labels, static_cast<double>(cumulative));
}

}  // namespace stagectl
