// The learned θ's file format (theta_store.hpp, docs/state.md).

#include "stagectl/io/theta_store.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <system_error>

#include "stagectl/control/control_schema.hpp"
#include "stagectl/io/config_json.hpp"
#include "stagectl/learning/listed_bases.hpp"

namespace stagectl {

namespace {

using nlohmann::ordered_json;

constexpr std::string_view kFormat = "stagectl learned state";
// The file ends with exactly this line and "}\n"; the checksum covers every byte before it.
constexpr std::string_view kChecksumLead = "  \"checksum\": \"fnv1a64:";
constexpr std::string_view kChecksumTail = "\"\n}\n";
constexpr std::size_t kHashDigits = 16;

// The configuration keys of the fingerprint (theta_store.hpp says why each changes θ's
// meaning); their values come from config_to_json, so a renamed key fails here, loudly.
constexpr std::string_view kFingerprintKeys[] = {
    "feedforward.mass",         "feedforward.damping",       "feedforward.time_advance_samples",
    "learning.parameters",      "learning.estimator",        "loop.rate_hz",
    "encoder.counts_per_meter", "actuator.newton_per_count", "can.interface",
    "can.tx_interface",         "can.rx_interface",          "can.node_id",
};
// The keys come in this order; the constants of the recorded bases (feedforward.bases.*) follow
// feedforward.time_advance_samples, so that a file of the papers' four bases has exactly the
// keys it had before the basis table.
constexpr std::size_t kKeysBeforeBasisConstants = 3;

// Whether the state file records basis i: the rule of every listing (listed_bases), so that a
// configuration that adds nothing to the papers' bases reads and writes the files it always did
// (an upgrade keeps what was learned).
bool recorded_basis(std::size_t i, const ControllerConfig& config) {
  return listed_bases(config.learning.learn, config.feedforward.theta)[i];
}

// The recorded bases' names, in table order, from a fingerprint's "theta.basis".
std::vector<std::string> recorded_names(const ThetaFingerprint& f) {
  std::vector<std::string> names;
  for (const auto& [key, value] : f.keys) {
    if (key != "theta.basis") continue;
    std::size_t from = 0;
    while (from <= value.size()) {
      const std::size_t comma = std::min(value.find(',', from), value.size());
      names.push_back(value.substr(from, comma - from));
      from = comma + 1;
    }
  }
  return names;
}

std::string hex16(std::uint64_t v) {
  char buf[kHashDigits + 1];
  for (std::size_t i = 0; i < kHashDigits; ++i) {
    buf[kHashDigits - 1 - i] = "0123456789abcdef"[v & 0xF];
    v >>= 4;
  }
  buf[kHashDigits] = '\0';
  return buf;
}

bool same_bits(double a, double b) {
  std::uint64_t x = 0, y = 0;
  std::memcpy(&x, &a, sizeof x);
  std::memcpy(&y, &b, sizeof y);
  return x == y;
}

[[noreturn]] void refuse(const std::string& why) {
  throw ThetaFileError(why);
}

const ordered_json& member(const ordered_json& j, const char* key, const char* where) {
  if (!j.is_object() || !j.contains(key)) {
    refuse(std::string("no \"") + key + "\" in " + where);
  }
  return j.at(key);
}

std::string string_member(const ordered_json& j, const char* key, const char* where) {
  const ordered_json& v = member(j, key, where);
  if (!v.is_string()) refuse(std::string("\"") + key + "\" in " + where + " is not a string");
  return v.get<std::string>();
}

}  // namespace

std::uint64_t fnv1a64(std::string_view bytes) {
  std::uint64_t h = 14695981039346656037ULL;
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ULL;
  }
  return h;
}

std::string shortest_double(double value) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, value);
  return std::string(buf, r.ptr);
}

std::string hex_double(double value) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, std::abs(value), std::chars_format::hex);
  return std::string(std::signbit(value) ? "-0x" : "0x") + std::string(buf, r.ptr);
}

double parse_hex_double(std::string_view text) {
  const bool negative = !text.empty() && text.front() == '-';
  std::string_view digits = negative ? text.substr(1) : text;
  if (digits.substr(0, 2) != "0x") refuse("'" + std::string(text) + "' is not a hex float");
  digits.remove_prefix(2);
  double v = 0.0;
  const auto r =
      std::from_chars(digits.data(), digits.data() + digits.size(), v, std::chars_format::hex);
  if (r.ec != std::errc() || r.ptr != digits.data() + digits.size() || digits.empty() ||
      digits.front() == '-' || digits.front() == '+') {
    refuse("'" + std::string(text) + "' is not a hex float");
  }
  return negative ? -v : v;
}

std::string ThetaFingerprint::text() const {
  std::string out;
  for (const auto& [key, value] : keys) out += key + "=" + value + "\n";
  return out;
}

std::uint64_t ThetaFingerprint::hash() const {
  return fnv1a64(text());
}

ThetaFingerprint theta_fingerprint(const ControllerConfig& config) {
  ThetaFingerprint f;
  std::string basis;
  std::vector<std::string_view> constants;  // the recorded bases' constants, each once
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!recorded_basis(i, config)) continue;
    if (!basis.empty()) basis += ',';
    basis += kBasisNames[i];
    if (kBasisTable[i].constant == nullptr) continue;
    const std::string_view key = basis_constant_key(kBasisTable[i].constant);
    if (std::find(constants.begin(), constants.end(), key) == constants.end()) {
      constants.push_back(key);
    }
  }
  f.keys.emplace_back("theta.basis", basis);
  const nlohmann::json all = config_to_json(config);
  const auto value_of = [&](std::string_view key) {
    const nlohmann::json* node = &all;
    std::size_t from = 0;
    while (from <= key.size()) {
      const std::size_t dot = std::min(key.find('.', from), key.size());
      const std::string part(key.substr(from, dot - from));
      if (!node->is_object() || !node->contains(part)) {
        throw std::logic_error("theta fingerprint: no configuration key " + std::string(key));
      }
      node = &(*node)[part];
      from = dot + 1;
    }
    return node->dump();
  };
  std::size_t n = 0;
  for (const std::string_view key : kFingerprintKeys) {
    f.keys.emplace_back(std::string(key), value_of(key));
    if (++n == kKeysBeforeBasisConstants) {
      for (const std::string_view c : constants) {
        const std::string path = "feedforward.bases." + std::string(c);
        f.keys.emplace_back(path, value_of(path));
      }
    }
  }
  return f;
}

std::optional<std::string> fingerprint_mismatch(const ThetaFingerprint& file,
                                                const ThetaFingerprint& config) {
  std::string out;
  auto add = [&](const std::string& s) { out += (out.empty() ? "" : "; ") + s; };
  for (const auto& [key, value] : config.keys) {
    const std::string* theirs = nullptr;
    for (const auto& kv : file.keys) {
      if (kv.first == key) theirs = &kv.second;
    }
    if (theirs == nullptr) {
      add(key + " is not in the file (the configuration has " + value + ")");
    } else if (*theirs != value) {
      add(key + " is " + *theirs + " in the file, " + value + " in the configuration");
    }
  }
  for (const auto& [key, value] : file.keys) {
    bool known = false;
    for (const auto& kv : config.keys) known = known || kv.first == key;
    if (!known) add(key + " (" + value + ") is in the file only");
  }
  if (out.empty()) return std::nullopt;
  return out;
}

std::string format_theta_file(const ThetaRecord& record) {
  ordered_json j = ordered_json::object();
  j["format"] = std::string(kFormat);
  j["version"] = kThetaFileVersion;
  j["saved_utc"] = record.saved_utc;
  j["saved_by"] = record.saved_by;
  j["config"] = record.config_source;
  j["cycle"] = record.cycle;
  j["run_time_s"] = record.run_time_s;
  ordered_json& theta = j["theta"] = ordered_json::object();
  const std::vector<std::string> names = recorded_names(record.fingerprint);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (std::find(names.begin(), names.end(), kBasisNames[i]) == names.end()) continue;
    const double v = record.theta[i];
    const std::string hex = hex_double(v);
    // Both spellings must read back to the very same double, or the file would lie.
    if (!std::isfinite(v) || !same_bits(parse_hex_double(hex), v) ||
        !same_bits(ordered_json::parse(ordered_json(v).dump()).get<double>(), v)) {
      throw std::logic_error("theta file: " + std::string(kBasisNames[i]) + " = " +
                             shortest_double(v) + " does not round-trip");
    }
    theta[std::string(kBasisNames[i])] = {{"hex", hex}, {"value", v}};
  }
  ordered_json& fp = j["fingerprint"] = ordered_json::object();
  fp["hash"] = "fnv1a64:" + hex16(record.fingerprint.hash());
  ordered_json& keys = fp["keys"] = ordered_json::object();
  for (const auto& [key, value] : record.fingerprint.keys) keys[key] = value;
  // The object without its closing brace, then the checksum member over all of it.
  std::string body = j.dump(2);
  if (body.size() < 2 || body.substr(body.size() - 2) != "\n}") {
    throw std::logic_error("theta file: unexpected JSON layout");
  }
  body.resize(body.size() - 2);
  body += ",\n";
  return body + std::string(kChecksumLead) + hex16(fnv1a64(body)) + std::string(kChecksumTail);
}

ThetaRecord parse_theta_file(std::string_view bytes) {
  if (bytes.empty()) refuse("the file is empty");
  const auto lead = bytes.rfind(std::string("\n") + std::string(kChecksumLead));
  const std::size_t tail_size = kChecksumLead.size() + kHashDigits + kChecksumTail.size();
  if (lead == std::string_view::npos || bytes.size() - (lead + 1) != tail_size ||
      bytes.substr(bytes.size() - kChecksumTail.size()) != kChecksumTail) {
    refuse("truncated or not a stagectl θ file: it does not end with its checksum line");
  }
  const std::string_view body = bytes.substr(0, lead + 1);
  const std::string_view stored = bytes.substr(lead + 1 + kChecksumLead.size(), kHashDigits);
  const std::string computed = hex16(fnv1a64(body));
  if (stored != computed) {
    refuse("checksum mismatch (file says fnv1a64:" + std::string(stored) + ", its bytes give " +
           computed + "): the file is corrupt or was edited");
  }
  ordered_json j;
  try {
    j = ordered_json::parse(bytes);
  } catch (const std::exception& e) {
    refuse(std::string("unparsable JSON: ") + e.what());
  }
  if (string_member(j, "format", "the file") != kFormat) refuse("not a stagectl θ file");
  const ordered_json& version = member(j, "version", "the file");
  if (!version.is_number_integer() || version.get<int>() != kThetaFileVersion) {
    refuse("version " + version.dump() + ": this stagectld reads version " +
           std::to_string(kThetaFileVersion));
  }
  ThetaRecord r;
  r.saved_utc = string_member(j, "saved_utc", "the file");
  r.saved_by = string_member(j, "saved_by", "the file");
  r.config_source = string_member(j, "config", "the file");
  const ordered_json& cycle = member(j, "cycle", "the file");
  const ordered_json& time = member(j, "run_time_s", "the file");
  if (!cycle.is_number_integer() || !time.is_number()) refuse("cycle or run_time_s not numbers");
  r.cycle = cycle.get<std::int64_t>();
  r.run_time_s = time.get<double>();
  const ordered_json& fp = member(j, "fingerprint", "the file");
  const std::string hash = string_member(fp, "hash", "fingerprint");
  const ordered_json& keys = member(fp, "keys", "fingerprint");
  if (!keys.is_object()) refuse("fingerprint.keys is not an object");
  for (const auto& [key, value] : keys.items()) {
    if (!value.is_string()) refuse("fingerprint key " + key + " is not a string");
    r.fingerprint.keys.emplace_back(key, value.get<std::string>());
  }
  // The values of the bases the file records (its fingerprint's theta.basis); the others are 0.
  const ordered_json& theta = member(j, "theta", "the file");
  const std::vector<std::string> names = recorded_names(r.fingerprint);
  for (const std::string& name : names) {
    const std::optional<std::size_t> i = basis_index(name);
    if (!i) refuse("theta.basis names '" + name + "', which is not a basis of this stagectld");
    const ordered_json& entry = member(theta, name.c_str(), "theta");
    const double hex = parse_hex_double(string_member(entry, "hex", ("theta." + name).c_str()));
    const ordered_json& value = member(entry, "value", ("theta." + name).c_str());
    if (!value.is_number() || !same_bits(value.get<double>(), hex)) {
      refuse("theta." + name + ": its hex and decimal values differ");
    }
    r.theta[*i] = hex;
  }
  if (theta.size() != names.size()) refuse("theta has other members than its theta.basis names");
  if (hash != "fnv1a64:" + hex16(r.fingerprint.hash())) {
    refuse("the fingerprint's hash does not match its keys");
  }
  return r;
}

std::optional<std::string> theta_trust_problem(const Theta& theta, const LearningParams& learning) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const std::string name(kBasisNames[i]);
    if (!std::isfinite(theta[i])) return "theta." + name + " is not finite";
    if (!learning.learn[i]) continue;
    const double lo = learning.theta_min[i];
    const double hi = learning.theta_max[i];
    const bool bounded = !(lo == 0.0 && hi == 0.0);  // 0, 0: no clamp (learner.hpp)
    if (bounded && (theta[i] < lo || theta[i] > hi)) {
      return "theta." + name + " = " + shortest_double(theta[i]) +
             " lies outside the learning trust region [" + shortest_double(lo) + ", " +
             shortest_double(hi) + "]";
    }
  }
  return std::nullopt;
}

Theta theta_to_resume(const Theta& saved, const ControllerConfig& config) {
  Theta out = config.feedforward.theta;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (config.learning.learn[i]) out[i] = saved[i];
  }
  return out;
}

ThetaFileVerdict check_theta_file(std::string_view bytes, const ControllerConfig& config) {
  ThetaFileVerdict v;
  ThetaRecord record;
  try {
    record = parse_theta_file(bytes);
  } catch (const ThetaFileError& e) {
    v.refusal = e.what();
    return v;
  }
  if (auto mismatch = fingerprint_mismatch(record.fingerprint, theta_fingerprint(config))) {
    v.refusal = "it was learned for another configuration: " + *mismatch;
    return v;
  }
  if (auto problem = theta_trust_problem(theta_to_resume(record.theta, config), config.learning)) {
    v.refusal = *problem;
    return v;
  }
  v.record = std::move(record);
  return v;
}

ThetaLoad read_theta_file(const std::string& path, const ControllerConfig& config) {
  namespace fs = std::filesystem;
  ThetaLoad out;
  std::error_code ec;
  if (!fs::exists(path, ec) && !ec) return out;
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream buf;
    if (in) buf << in.rdbuf();
    if (!in || in.bad()) {
      out.refused = "cannot read it";
    } else {
      bytes = buf.str();
    }
  }
  if (out.refused.empty()) {
    ThetaFileVerdict verdict = check_theta_file(bytes, config);
    if (verdict.record) {
      out.outcome = ThetaLoad::Outcome::kLoaded;
      out.theta = theta_to_resume(verdict.record->theta, config);
      out.record = std::move(verdict.record);
      return out;
    }
    out.refused = std::move(verdict.refusal);
  }
  out.outcome = ThetaLoad::Outcome::kRefused;
  return out;
}

ThetaLoad load_theta_file(const std::string& path, const ControllerConfig& config) {
  namespace fs = std::filesystem;
  ThetaLoad out = read_theta_file(path, config);
  if (out.outcome != ThetaLoad::Outcome::kRefused) return out;
  std::error_code ec;
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm);
  const std::string base = path + ".rejected-" + stamp;
  std::string aside = base;
  for (int n = 2; fs::exists(aside, ec); ++n) aside = base + "-" + std::to_string(n);
  fs::rename(path, aside, ec);
  if (ec) {
    out.move_error = ec.message();
  } else {
    out.moved_aside_to = aside;
  }
  return out;
}

std::string theta_yaml_snippet(const Theta& theta, std::string_view comment) {
  std::string out;
  std::string_view rest = comment;
  while (!rest.empty()) {
    const auto nl = rest.find('\n');
    out += "# " + std::string(rest.substr(0, nl)) + "\n";
    rest = nl == std::string_view::npos ? std::string_view() : rest.substr(nl + 1);
  }
  out += "feedforward:\n  theta: {";
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    out += (i ? ", " : "") + std::string(kBasisNames[i]) + ": " + shortest_double(theta[i]);
  }
  out += "}\n";
  return out;
}

}  // namespace stagectl
