// The learned θ's file (io/theta_store.hpp): θ round-trips bit for bit, a file cut at any
// byte or with any single byte changed is refused (and moved aside, never used or deleted), a
// configuration whose θ means something else is refused naming the key, θ outside the trust
// region is refused, and the `params --yaml` snippet reads back through the config loader to
// the same doubles.

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/theta_store.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;
using test::source;

bool same_bits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

ControllerConfig three_body() {
  return load_controller_config(source("config/three-body.yaml"));
}

ThetaRecord record_for(const ControllerConfig& c, const Theta& theta) {
  ThetaRecord r;
  r.theta = theta;
  r.cycle = 123456;
  r.run_time_s = 12.3457;
  r.saved_utc = "2026-12-17T19:30:00Z";
  r.saved_by = "stop";
  r.config_source = c.source;
  r.fingerprint = theta_fingerprint(c);
  return r;
}

// Values whose decimal spelling is hard: a third, a subnormal, −0, the largest double.
const Theta kAwkward = {-0.0, 1.0 / 3.0, 4.9406564584124654e-324,
                        -std::numeric_limits<double>::max()};

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/stagectl-theta-XXXXXX";
    path_ = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

void write(const std::string& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(ThetaStore, RoundTripsBitForBit) {
  const ControllerConfig c = three_body();
  // The three-body case learns acceleration and snap; every value is kept in the file anyway.
  const std::string bytes = format_theta_file(record_for(c, kAwkward));
  const ThetaRecord back = parse_theta_file(bytes);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_TRUE(same_bits(back.theta[i], kAwkward[i])) << kBasisNames[i];
  }
  EXPECT_TRUE(std::signbit(back.theta[0]));  // −0 stays −0
  EXPECT_EQ(back.cycle, 123456);
  EXPECT_TRUE(same_bits(back.run_time_s, 12.3457));
  EXPECT_EQ(back.saved_by, "stop");
  EXPECT_EQ(back.fingerprint.keys, theta_fingerprint(c).keys);
  // Writing what was read gives the same bytes: the format has one spelling per record.
  EXPECT_EQ(format_theta_file(back), bytes);
  EXPECT_EQ(hex_double(1.5), "0x1.8p+0");
  EXPECT_TRUE(same_bits(parse_hex_double("-0x1.8p+1"), -3.0));
  EXPECT_THROW(parse_hex_double("1.5"), ThetaFileError);
  EXPECT_THROW(parse_hex_double("0x1.8p+1junk"), ThetaFileError);
}

TEST(ThetaStore, FingerprintNamesWhatThetaMeans) {
  const ThetaFingerprint f = theta_fingerprint(three_body());
  const std::string text = f.text();
  // The papers' four bases only (the three-body case learns acceleration and snap): no basis
  // constant, so the keys are those of every state file before the basis table.
  for (const std::string& key :
       {std::string("theta.basis=velocity,acceleration,jerk,snap\n"),
        std::string("feedforward.mass=4.08\n"),
        std::string("learning.parameters=[\"acceleration\",\"snap\"]\n"),
        std::string("learning.estimator=\"window\"\n"), std::string("loop.rate_hz=10000.0\n"),
        std::string("encoder.counts_per_meter=10000000000.0\n"),
        std::string("actuator.newton_per_count=1e-06\n")}) {
    EXPECT_NE(text.find(key), std::string::npos) << key << " not in\n" << text;
  }
  EXPECT_EQ(text.find("feedforward.bases"), std::string::npos) << text;
  EXPECT_EQ(f.hash(), fnv1a64(text));
  // FNV-1a 64 of "a" (the published test vector): the constants are the standard ones.
  EXPECT_EQ(fnv1a64("a"), 0xaf63dc4c8601ec8cULL);
}

// A learned basis beyond the papers' four is recorded, and so is the constant that gives its θ
// a meaning (a ripple θ is an amplitude at one magnet pitch); a basis neither learned nor
// started from θ ≠ 0 is not, and neither is a constant only unrecorded bases use.
TEST(ThetaStore, ARecordedBasisBringsItsConstantIntoTheFingerprint) {
  ControllerConfig c = three_body();
  const std::size_t coulomb = *basis_index("coulomb");
  const std::size_t ripple = *basis_index("ripple_sin1");
  c.feedforward.bases.coulomb_band = 1e-4;
  c.feedforward.bases.ripple_period = 0.05;
  c.learning.learn[coulomb] = true;
  const std::string text = theta_fingerprint(c).text();
  EXPECT_NE(text.find("theta.basis=velocity,acceleration,jerk,snap,coulomb\n"), std::string::npos)
      << text;
  EXPECT_NE(text.find("feedforward.bases.coulomb_band=0.0001\n"), std::string::npos) << text;
  EXPECT_EQ(text.find("ripple_period"), std::string::npos) << text;
  // A changed band changes what the coulomb θ means: the file is refused, naming the key.
  Theta theta{0.0, -0.08, 0.0, -2.5e-7};
  theta[coulomb] = 0.98;
  const std::string bytes = format_theta_file(record_for(c, theta));
  const ThetaFileVerdict same = check_theta_file(bytes, c);
  ASSERT_TRUE(same.record.has_value()) << same.refusal;
  EXPECT_TRUE(same_bits(same.record->theta[coulomb], 0.98));
  ControllerConfig wider = c;
  wider.feedforward.bases.coulomb_band = 2e-4;
  const ThetaFileVerdict other = check_theta_file(bytes, wider);
  EXPECT_FALSE(other.record.has_value());
  EXPECT_NE(other.refusal.find("feedforward.bases.coulomb_band"), std::string::npos)
      << other.refusal;
  // Started from θ ≠ 0 without being learned: recorded too.
  ControllerConfig started = three_body();
  started.feedforward.bases.ripple_period = 0.05;
  started.feedforward.theta[ripple] = -0.01;
  EXPECT_NE(theta_fingerprint(started).text().find("snap,ripple_sin1\n"), std::string::npos);
}

// A file the daemon wrote before the basis table (the demo's θ after a run, kept verbatim in
// tests/data/state) loads into today's daemon with the same configuration: an upgrade keeps
// what was learned, bit for bit, and a save writes the same bytes back.
TEST(ThetaStore, AStateFileFromBeforeTheBasisTableStillLoads) {
  std::ifstream in(source("tests/data/state/demo-theta-before-basis-table.json"), std::ios::binary);
  const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  ASSERT_FALSE(bytes.empty());
  const ControllerConfig c = load_controller_config(source("config/demo.yaml"));
  const ThetaFileVerdict v = check_theta_file(bytes, c);
  ASSERT_TRUE(v.record.has_value()) << v.refusal;
  EXPECT_TRUE(same_bits(v.record->theta[1], -0x1.47c344fff1aedp-4));
  EXPECT_TRUE(same_bits(v.record->theta[3], -0x1.0ee1aecad11a6p-22));
  for (std::size_t i = static_cast<std::size_t>(Basis::kSnap) + 1; i < kBasisCount; ++i)
    EXPECT_EQ(v.record->theta[i], 0.0);
  EXPECT_EQ(format_theta_file(*v.record), bytes);
}

TEST(ThetaStore, TruncatedAtEveryByteOffsetIsRefusedAndMovedAside) {
  const ControllerConfig c = three_body();
  const std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  ASSERT_TRUE(check_theta_file(bytes, c).record.has_value());
  TempDir dir;
  const std::string file = dir.path() + "/theta.json";
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    const std::string cut = bytes.substr(0, n);
    EXPECT_THROW(parse_theta_file(cut), ThetaFileError) << "cut at " << n;
    write(file, cut);
    const ThetaLoad load = load_theta_file(file, c);
    ASSERT_EQ(load.outcome, ThetaLoad::Outcome::kRefused) << "cut at " << n;
    EXPECT_FALSE(load.refused.empty());
    ASSERT_FALSE(load.moved_aside_to.empty()) << load.move_error;
    EXPECT_FALSE(fs::exists(file));
    EXPECT_EQ(slurp(load.moved_aside_to), cut);  // kept as it was, for a human to look at
    fs::remove(load.moved_aside_to);
  }
  // The whole file loads, and stays where it is.
  write(file, bytes);
  const ThetaLoad whole = load_theta_file(file, c);
  EXPECT_EQ(whole.outcome, ThetaLoad::Outcome::kLoaded) << whole.refused;
  EXPECT_TRUE(fs::exists(file));
}

// read_theta_file (restore-learning's reader of theta.json.prev) checks as load_theta_file
// does but leaves a refused file where it is, byte for byte, and nothing beside it.
TEST(ThetaStore, ReadRefusesWithoutMovingTheFile) {
  const ControllerConfig c = three_body();
  const std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  TempDir dir;
  const std::string file = dir.path() + "/" + std::string(kThetaPreviousFileName);
  EXPECT_EQ(read_theta_file(file, c).outcome, ThetaLoad::Outcome::kMissing);
  for (const std::size_t n : {std::size_t{0}, bytes.size() / 3, bytes.size() - 1}) {
    const std::string cut = bytes.substr(0, n);
    write(file, cut);
    const ThetaLoad read = read_theta_file(file, c);
    ASSERT_EQ(read.outcome, ThetaLoad::Outcome::kRefused) << "cut at " << n;
    EXPECT_FALSE(read.refused.empty());
    EXPECT_TRUE(read.moved_aside_to.empty());
    EXPECT_EQ(slurp(file), cut);
    EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
  }
  ControllerConfig other = c;
  other.feedforward.mass = 4.0;
  write(file, bytes);
  EXPECT_NE(read_theta_file(file, other).refused.find("feedforward.mass"), std::string::npos);
  const ThetaLoad read = read_theta_file(file, c);
  ASSERT_EQ(read.outcome, ThetaLoad::Outcome::kLoaded) << read.refused;
  EXPECT_TRUE(same_bits(read.theta[1], -0.0812));
}

TEST(ThetaStore, AnyChangedByteIsRefused) {
  const ControllerConfig c = three_body();
  const std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    for (const int flip : {0x01, 0x20, 0x80}) {
      std::string bad = bytes;
      bad[i] = static_cast<char>(static_cast<unsigned char>(bad[i]) ^ flip);
      const ThetaFileVerdict v = check_theta_file(bad, c);
      EXPECT_FALSE(v.record.has_value()) << "byte " << i << " ^ " << flip;
      EXPECT_FALSE(v.refusal.empty());
    }
  }
  // A file extended after its end is refused too (it no longer ends with its checksum line).
  EXPECT_FALSE(check_theta_file(bytes + "\n", c).record.has_value());
}

TEST(ThetaStore, FingerprintMismatchNamesTheKey) {
  const ControllerConfig c = three_body();
  const std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  struct Case {
    const char* key;
    void (*change)(ControllerConfig&);
  };
  const Case cases[] = {
      {"feedforward.mass", [](ControllerConfig& x) { x.feedforward.mass = 4.1; }},
      {"feedforward.damping", [](ControllerConfig& x) { x.feedforward.damping = 1.0; }},
      {"encoder.counts_per_meter", [](ControllerConfig& x) { x.encoder.counts_per_meter = 1e9; }},
      {"actuator.newton_per_count",
       [](ControllerConfig& x) { x.actuator.newton_per_count = 2e-6; }},
      {"loop.rate_hz", [](ControllerConfig& x) { x.loop.rate_hz = 8000.0; }},
      {"learning.estimator",
       [](ControllerConfig& x) { x.learning.estimator = EstimatorKind::kLowpass; }},
      {"learning.parameters", [](ControllerConfig& x) { x.learning.learn[2] = true; }},
      {"can.node_id", [](ControllerConfig& x) { x.can.node_id = 2; }},
  };
  for (const Case& k : cases) {
    ControllerConfig other = c;
    k.change(other);
    const ThetaFileVerdict v = check_theta_file(bytes, other);
    EXPECT_FALSE(v.record.has_value()) << k.key;
    EXPECT_NE(v.refusal.find(k.key), std::string::npos) << k.key << ": " << v.refusal;
    // Only that key is named.
    for (const Case& j : cases) {
      if (std::string(j.key) != k.key) {
        EXPECT_EQ(v.refusal.find(j.key), std::string::npos) << k.key << ": " << v.refusal;
      }
    }
  }
  ControllerConfig other = c;
  other.feedforward.mass = 4.1;
  const std::string why = *fingerprint_mismatch(theta_fingerprint(c), theta_fingerprint(other));
  EXPECT_NE(why.find("feedforward.mass is 4.08 in the file, 4.1 in the configuration"),
            std::string::npos)
      << why;
  // Keys that do not change θ's meaning (a gain, the travel) do not refuse it.
  other = c;
  other.feedback.pid.kp *= 1.1;
  other.limits.position_max = 0.4;
  EXPECT_TRUE(check_theta_file(bytes, other).record.has_value());
}

TEST(ThetaStore, ThetaOutsideTheTrustRegionIsRefused) {
  ControllerConfig c = three_body();
  c.learning.theta_min[1] = -0.05;  // acceleration in [−0.05, 0.05] N s²/m
  c.learning.theta_max[1] = 0.05;
  const std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  const ThetaFileVerdict v = check_theta_file(bytes, c);
  EXPECT_FALSE(v.record.has_value());
  EXPECT_NE(v.refusal.find("theta.acceleration = -0.0812 lies outside the learning trust region"),
            std::string::npos)
      << v.refusal;
  c.learning.theta_min[1] = -0.1;
  EXPECT_TRUE(check_theta_file(bytes, c).record.has_value());
  // A non-finite value is never usable (the writer refuses to write one).
  EXPECT_TRUE(theta_trust_problem({0.0, NAN, 0.0, 0.0}, c.learning).has_value());
  EXPECT_THROW(format_theta_file(record_for(c, {0.0, INFINITY, 0.0, 0.0})), std::logic_error);
}

TEST(ThetaStore, OtherVersionsAreRefusedWithTheReason) {
  const ControllerConfig c = three_body();
  std::string bytes = format_theta_file(record_for(c, {0.0, -0.0812, 0.0, -4.1e-7}));
  const std::string from = "\"version\": 1,";
  bytes.replace(bytes.find(from), from.size(), "\"version\": 2,");
  // Re-seal it, as a newer stagectld would have written it.
  const auto lead = bytes.rfind("\n  \"checksum\"");
  const std::string body = bytes.substr(0, lead + 1);
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(fnv1a64(body)));
  bytes = body + "  \"checksum\": \"fnv1a64:" + hex + "\"\n}\n";
  const ThetaFileVerdict v = check_theta_file(bytes, c);
  EXPECT_NE(v.refusal.find("version 2: this stagectld reads version 1"), std::string::npos)
      << v.refusal;
}

TEST(ThetaStore, ResumeTakesOnlyTheLearnedParametersFromTheFile) {
  ControllerConfig c = three_body();  // learns acceleration and snap
  c.feedforward.theta = {0.25, 0.0, 1e-4, 0.0};
  const Theta resumed = theta_to_resume({9.0, -0.08, 9.0, -4e-7}, c);
  EXPECT_EQ(resumed[0], 0.25);  // not learned: the configuration's
  EXPECT_EQ(resumed[1], -0.08);
  EXPECT_EQ(resumed[2], 1e-4);
  EXPECT_EQ(resumed[3], -4e-7);
}

TEST(ThetaStore, YamlSnippetReadsBackToTheSameDoubles) {
  const Theta theta = {0.0, -0.081234567890123456, 1.0 / 3.0, -4.2170000000000001e-7};
  const std::string snippet = theta_yaml_snippet(theta, "learned θ\nReplace feedforward.theta");
  EXPECT_EQ(snippet.rfind("# learned θ\n# Replace feedforward.theta\nfeedforward:\n  theta: {", 0),
            0u)
      << snippet;
  // Fold it into the three-body configuration: its theta line replaced by the snippet's.
  std::string yaml = slurp(source("config/three-body.yaml"));
  const std::string theta_line = snippet.substr(snippet.find("  theta: {"));
  const auto at = yaml.find("  theta: {");
  ASSERT_NE(at, std::string::npos);
  yaml.replace(at, yaml.find('\n', at) + 1 - at, theta_line);
  TempDir dir;
  write(dir.path() + "/folded.yaml", yaml);
  const ControllerConfig folded = load_controller_config(dir.path() + "/folded.yaml");
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_TRUE(same_bits(folded.feedforward.theta[i], theta[i])) << kBasisNames[i];
  }
}

}  // namespace
}  // namespace stagectl
