#pragma once
// Estimators of θ^δ (docs/learning.md, "Estimators"):
//  - WindowEstimator: the exact receding-horizon least squares over the last N samples,
//    van Keulen, Kleefstra, Beerens, eq. (15) (van Keulen et al., eq. (32) in vector form),
//    kept as running compensated sums: O(k²) per sample, never recomputed over the window.
//  - LowpassEstimator: the first-order low-pass approximation with constant gain C,
//    van Keulen, Kleefstra, Beerens, eq. (16).
// Both work on the k ≤ kMaxLearned learned parameters in packed order. noalloc_* functions run on
// the learning thread, allocate nothing and never throw.

#include <Eigen/Dense>
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace stagectl {

// θ's capacity (kMaxBases, control/basis.hpp): every loop runs over the k learned entries only.
inline constexpr int kMaxLearned = 16;
using PackedMatrix = Eigen::Matrix<double, kMaxLearned, kMaxLearned>;
using PackedVector = Eigen::Matrix<double, kMaxLearned, 1>;

// Neumaier's compensated summation: the residue after adding and later subtracting the same
// terms is O(eps²·Σ|x|), so a 1 µm move after a 200 mm move (energy ratio ~1e-11) is not
// swamped by the round-off of the large one. Each addition's rounding error is taken by
// Knuth's TwoSum, exact whatever the operands' magnitudes: the same error, bit for bit, as
// Neumaier's Fast2Sum on the larger operand first, without its unpredictable branch (Higham,
// Accuracy and Stability of Numerical Algorithms, 2nd ed., 4.3).
struct CompensatedSum {
  double sum = 0.0;
  double compensation = 0.0;
  void add(double x) {
    const double t = sum + x;
    const double x_rounded = t - sum;
    compensation += (sum - (t - x_rounded)) + (x - x_rounded);
    sum = t;
  }
  double value() const { return sum + compensation; }
  void reset() { sum = compensation = 0.0; }
};

// Result of the gated least-squares solve.
struct GatedSolve {
  PackedVector delta = PackedVector::Zero();  // θ^δ; zero in gated directions
  int rank = 0;                               // number of directions updated
  bool finite = true;                         // false: non-finite sums or solve
  // Per parameter (packed order): not excited in this window, so held (δᵢ = 0). See the
  // excitation rule below.
  std::array<bool, kMaxLearned> held{};
  // σ̂² = (Σe² − gᵀR⁺g)/(samples − rank of the identifiable block): the window's residual
  // variance per sample; negative when it could not be formed (too few samples).
  double residual_variance = -1.0;
};

// The per-parameter excitation rule (docs/learning.md, 4.2 "Excitation"): parameter i is
// excited in the window when the standard error of its estimate, σ √[R⁺]ᵢᵢ with
// σ² = max(σ̂², noise_variance), is at most max_standard_error (in units of θᵢ^IV, like θ^δ).
// R⁺ is the pseudo-inverse over the identifiable eigen-directions. 0 disables a term.
struct ExcitationRule {
  double noise_variance = 0.0;      // floor of the per-sample residual variance [m²]
  double max_standard_error = 0.0;  // largest standard error of an excited θᵢ^δ
};

// The eigenvectors of the last gated solve, kept by the caller for the next one (one per
// estimator, on the learning thread; fixed size, no allocation). Consecutive windows differ by
// one sample, so the previous eigenvectors nearly diagonalise the next normalised Gram matrix
// and the warm-started Jacobi needs a sweep or two instead of a dozen. Used only when the next
// solve normalises the same excited parameters; the counters say how often it was.
struct EigenWarmStart {
  PackedMatrix vectors = PackedMatrix::Identity();
  std::array<int, kMaxLearned> index{};  // the excited parameters the vectors belong to
  int size = 0;                          // their number; 0: nothing to start from
  std::uint64_t warm_solves = 0;         // solves that converged from the warm start
  std::uint64_t cold_solves = 0;         // solves from the identity (no start, or fallback)
  void reset() { size = 0; }
};

// Solves R δ = g over the first k entries with scale-free excitation gating:
// a parameter whose R_ii is not a positive normal number, or whose regressor energy is below
// unexcited_ratio × the largest one, is unexcited (δ_i = 0); the rest is normalised by the
// diagonal (a correlation matrix, independent of move size and of each φᵢ's units), eigen-
// decomposed (cyclic Jacobi, fixed size, no allocation) and solved in the span of the
// eigenvalues ≥ collinearity_tolerance × the largest.
// Significance gate (when min_t > 0 and samples > rank): with the window's error energy Σe²,
// the residual variance σ̂² = (Σe² − gᵀR⁺g)/(samples − rank) gives each eigen-direction's
// standard error; a direction whose estimate is below min_t standard errors (|t| < min_t)
// gets no update. The t-statistic is scale-free. Real-time safe.
// warm_start (optional): the previous solve's eigenvectors, updated here (EigenWarmStart).
// Excitation rule (when rule.max_standard_error > 0): a parameter whose estimate's standard
// error exceeds the bound is held (δᵢ = 0, held[i]), the others keep their joint estimate.
GatedSolve gated_solve(const PackedMatrix& R, const PackedVector& g, int k,
                       double collinearity_tolerance, double unexcited_ratio,
                       double error_energy = 0.0, std::size_t samples = 0, double min_t = 0.0,
                       const ExcitationRule& rule = {}, EigenWarmStart* warm_start = nullptr);

// The pseudo-inverse of the leading k×k block of a symmetric positive semi-definite R in the
// normalised coordinates gated_solve uses: R⁺ = D V Λ⁺ Vᵀ D with D = diag(R)^(-1/2), over the
// eigen-directions with λ ≥ collinearity_tolerance × the largest; a parameter whose R_ii is not
// a positive normal number or is below unexcited_ratio × the largest has a zero row and column.
// Returns false on non-finite input or when the eigen-decomposition fails (inverse then zero).
// Real-time safe.
bool gated_pseudo_inverse(const PackedMatrix& R, int k, double collinearity_tolerance,
                          double unexcited_ratio, PackedMatrix& inverse);

// Eigen-decomposition of the leading k×k block of a symmetric matrix by cyclic Jacobi.
// Returns false if it did not converge or met non-finite values. Real-time safe.
bool jacobi_eigen(const PackedMatrix& A, int k, PackedVector& eigenvalues,
                  PackedMatrix& eigenvectors);

// The same, started from a guess of the eigenvectors (the leading k×k block of start's
// columns, re-orthonormalised here): the sweeps run on startᵀ A start, to the same convergence
// test as the cold start. Returns false if it did not converge, met non-finite values, A is
// zero or start is not a basis; the caller then starts cold. Real-time safe.
bool jacobi_eigen_from(const PackedMatrix& A, int k, const PackedMatrix& start,
                       PackedVector& eigenvalues, PackedMatrix& eigenvectors);

class WindowEstimator {
 public:
  WindowEstimator() = default;
  WindowEstimator(int k, std::size_t window_samples);  // allocates the ring

  // Adds sample (φ, e) and drops the one leaving the window. Real-time safe.
  void noalloc_push(const PackedVector& phi, double error);
  void reset();
  PackedMatrix gram() const;    // R = Σ φ φᵀ over the window
  PackedVector moment() const;  // g = Σ φ e over the window
  double error_energy() const;  // Σ e² over the window
  std::size_t size() const { return count_; }
  std::size_t capacity() const { return window_; }
  bool sums_finite() const;

 private:
  int k_ = 0;
  std::size_t window_ = 0;
  std::size_t head_ = 0;
  std::size_t count_ = 0;
  std::vector<double> ring_;  // window_ × (k + 1): φ₁..φ_k, e
  std::array<CompensatedSum, kMaxLearned * kMaxLearned> r_{};
  std::array<CompensatedSum, kMaxLearned> g_{};
  CompensatedSum ee_{};
};

class LowpassEstimator {
 public:
  LowpassEstimator() = default;
  // gain: k×k constant C; horizon T: ω_T = 1/T, discretised exactly: a = exp(−Ts/T).
  LowpassEstimator(int k, const PackedMatrix& gain, double horizon, double sample_time);

  // θ^δ ← a θ^δ + (1 − a) C φ e, and the horizon's information R_T ← a R_T + (1 − a) φ φᵀ.
  // Real-time safe.
  void noalloc_push(const PackedVector& phi, double error);
  void reset() {
    state_.setZero();
    information_.setZero();
  }
  const PackedVector& state() const { return state_; }
  const PackedMatrix& gain() const { return gain_; }
  // R_T: φ φᵀ low-passed over the horizon, as θ^δ is (lower triangle filled).
  const PackedMatrix& information() const { return information_; }

  // The excitation rule (docs/learning.md, 4.3 "Excitation"): parameter i is held when the
  // standard error of the best estimate the horizon's data allow,
  //   se(θᵢ^δ)² = σ² (1 − a)/(1 + a) [R_T⁻¹]ᵢᵢ,   σ² = rule.noise_variance,
  // exceeds rule.max_standard_error. R_T is inverted in normalised coordinates (unit diagonal)
  // with collinearity_tolerance added to the diagonal, so that a direction the horizon does not
  // resolve carries no information; a parameter with R_T,ii below unexcited_ratio × the largest
  // (or not a positive normal number) is held outright. Sets held[0..k) and returns the number
  // held; with rule.max_standard_error or rule.noise_variance ≤ 0 nothing is held. Real-time
  // safe.
  int noalloc_held(const ExcitationRule& rule, double collinearity_tolerance,
                   double unexcited_ratio, std::array<bool, kMaxLearned>& held) const;

 private:
  int k_ = 0;
  double a_ = 0.0;
  PackedMatrix gain_ = PackedMatrix::Zero();
  PackedVector state_ = PackedVector::Zero();
  PackedMatrix information_ = PackedMatrix::Zero();
};

}  // namespace stagectl
