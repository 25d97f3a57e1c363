#pragma once
// The learned θ as a file (docs/state.md): a versioned JSON text with θ bit-exact, the
// fingerprint of what θ means (the model, the parameter set, the instruments, the axis) and a
// checksum over the file's bytes, so that a truncated, corrupted, edited or foreign file is
// refused with the reason instead of being used. Text in, text out: the daemon
// (src/runtime/daemon_state.cpp) does the file system work (os/atomic_file.hpp).
// Start-up and non-real-time code only (allocation, exceptions).

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "stagectl/config/config.hpp"

namespace stagectl {

inline constexpr int kThetaFileVersion = 1;
inline constexpr std::string_view kThetaFileName = "theta.json";
// The θ before the last reset-learning, in the same format, next to kThetaFileName; read back
// by restore-learning (docs/state.md).
inline constexpr std::string_view kThetaPreviousFileName = "theta.json.prev";

// A file that cannot be used; what() says why (truncated, checksum, version, ...).
class ThetaFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// FNV-1a, 64 bit (offset basis 14695981039346656037, prime 1099511628211: the published
// FNV parameters). Each step is a bijection of the hash for a given byte, so any change of a
// single byte changes the result.
std::uint64_t fnv1a64(std::string_view bytes);

// What θ means: (key, canonical value) pairs. The keys are configuration key paths (their
// values as the running configuration's JSON writes them, config_to_json) plus "theta.basis",
// the names of the basis table's rows in order. Two configurations whose fingerprints are equal
// give θ the same meaning: the same m̂, ζ̂ and set-point advance (θ* = plant − model), the same
// bases' constants (a ripple θ is an amplitude at one period), the same learned set and
// estimator, the same sample time (θj* depends on Ts) and scalings (θ in N
// per unit of ψ r needs the same counts ↔ SI), on the same axis (interface, node).
struct ThetaFingerprint {
  std::vector<std::pair<std::string, std::string>> keys;
  std::string text() const;    // "key=value\n" per key, in order
  std::uint64_t hash() const;  // fnv1a64(text())
};
ThetaFingerprint theta_fingerprint(const ControllerConfig& config);
// nullopt when equal; otherwise every key that differs, is missing or is extra, named:
// "feedforward.mass is 4.08 in the file, 4.1 in the configuration; ...".
std::optional<std::string> fingerprint_mismatch(const ThetaFingerprint& file,
                                                const ThetaFingerprint& config);

// One saved θ.
struct ThetaRecord {
  Theta theta{};
  std::int64_t cycle = -1;    // the loop's last cycle when saved (−1: before the first)
  double run_time_s = 0.0;    // the run's time then [s]
  std::string saved_utc;      // "YYYY-MM-DDTHH:MM:SSZ"
  std::string saved_by;       // "interval", "save", "stop", "reset-learning" (the .prev file)
  std::string config_source;  // the configuration file of the run that saved it
  ThetaFingerprint fingerprint;
};

// The file's bytes. Each θ is written as a C99 hex float (exact) and as the shortest decimal
// that reads back to the same double; both are read back here and compared bit for bit
// before anything is returned (throws std::logic_error if not: a bug, never a file problem).
std::string format_theta_file(const ThetaRecord& record);
// Checksum, structure, version and the two spellings of each θ; throws ThetaFileError.
ThetaRecord parse_theta_file(std::string_view bytes);

// θ outside the trust region of a learned parameter, or not finite: the reason; else nullopt.
std::optional<std::string> theta_trust_problem(const Theta& theta, const LearningParams& learning);

// Everything a start-up needs: the file's θ usable with this configuration, or the reason it
// is not (parse_theta_file, fingerprint_mismatch, theta_trust_problem).
struct ThetaFileVerdict {
  std::optional<ThetaRecord> record;
  std::string refusal;  // empty when record is set
};
ThetaFileVerdict check_theta_file(std::string_view bytes, const ControllerConfig& config);

// The θ a run starts from when the file is accepted: the learned parameters from the file,
// the others from the configuration's feedforward.theta (they are the configuration's, not
// learned).
Theta theta_to_resume(const Theta& saved, const ControllerConfig& config);

// Start-up: reads the file at `path` and checks it against the configuration. A refused file
// (unreadable, corrupt, truncated, mismatched, outside the trust region) is renamed to
// <path>.rejected-<UTC time> (a free name: an earlier rejected file is never overwritten), so
// that it is neither used silently nor lost. Never throws for a file problem.
struct ThetaLoad {
  enum class Outcome { kMissing, kLoaded, kRefused };
  Outcome outcome = Outcome::kMissing;
  std::optional<ThetaRecord> record;  // kLoaded
  Theta theta{};                      // kLoaded: theta_to_resume(record->theta, config)
  std::string refused;                // kRefused: why
  std::string moved_aside_to;         // kRefused: where it went (empty: the rename failed)
  std::string move_error;             // kRefused: why the rename failed
};
ThetaLoad load_theta_file(const std::string& path, const ControllerConfig& config);
// The same checks, but a refused file stays where it is (moved_aside_to empty): restore-learning
// reads theta.json.prev with it, and a bad one must not be lost to a typo of the operator's.
ThetaLoad read_theta_file(const std::string& path, const ControllerConfig& config);

// `stagectl params --yaml`: a snippet to fold into the configuration file, e.g.
//   # <comment>
//   feedforward:
//     theta: {velocity: 0, acceleration: -0.0812, jerk: 0, snap: -4.1e-07}
// Values in the shortest decimal that reads back to the same double.
std::string theta_yaml_snippet(const Theta& theta, std::string_view comment);

// The shortest decimal text of a double that reads back to it (std::to_chars).
std::string shortest_double(double value);
// Hex float text ("0x1.8p+1", "-0x0p+0") and its exact reading (throws ThetaFileError).
std::string hex_double(double value);
double parse_hex_double(std::string_view text);

}  // namespace stagectl
