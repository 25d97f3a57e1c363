// Window and lowpass estimators with scale-free excitation gating: docs/learning.md,
// "Estimators" and "Excitation gating".
#include "stagectl/learning/estimator.hpp"

#include <algorithm>
#include <array>
#include <cfloat>
#include <cmath>
#include <stdexcept>
#include <string>

namespace stagectl {

namespace {

// Jacobi sweeps on the leading k×k block of the symmetric a, of which they read and write the
// upper triangle and the diagonal only, accumulating the rotations into v (a ← Jᵀ a J,
// v ← v J), until the off-diagonal energy is at most tolerance. Returns whether it
// converged within the sweep limit.
// Each sweep visits every pair once in the round-robin ("tournament") order: a round rotates
// disjoint pairs, whose angles depend only on their own 2×2 blocks, which the other rotations
// of the round do not touch (they commute). So a round's angles are computed together before
// any is applied, and the CPU overlaps their divisions and square roots, which in the
// row-by-row cyclic order form one dependent chain. With nine parameters this ordering took
// the warm-started step from 6.6 to 3.9 µs (bench_learning, BM_LearnerStepDistribution9), in
// as many sweeps (Brent, Luk 1985; Golub, Van Loan, Matrix Computations, "Parallel Jacobi").
// An entry whose square is below tolerance / (number of pairs) is not rotated: when all are,
// the sweeps have converged anyway, so this only saves the rotations of the last sweeps.
bool jacobi_sweeps(PackedMatrix& a, int k, double tolerance, PackedMatrix& v) {
  const int players = k + (k & 1);  // even; when k is odd, player k sits the round out
  const int seats = players - 1;    // rounds per sweep
  const int per_round = players / 2;
  const double entry_tolerance = tolerance / (0.5 * k * (k - 1) + 1.0);
  std::array<int, kMaxLearned / 2> ps{}, qs{};
  std::array<double, kMaxLearned / 2> ts{}, cs{}, ss{};
  for (int sweep = 0; sweep < 16; ++sweep) {
    double off = 0.0;
    for (int p = 0; p < k; ++p) {
      for (int q = p + 1; q < k; ++q) off += a(p, q) * a(p, q);
    }
    if (off <= tolerance) return true;
    for (int round = 0; round < seats; ++round) {
      // The circle method: player `seats` stays, the others move one seat per round, and
      // seat i plays seat −i (indices mod seats, without an integer division: two per pair
      // were a tenth of the sweeps).
      int rotations = 0;
      for (int i = 0; i < per_round; ++i) {
        int p = round + i;
        if (p >= seats) p -= seats;
        if (i == 0) p = seats;
        int q = round - i;
        if (q < 0) q += seats;
        if (p > q) std::swap(p, q);
        if (q >= k) continue;  // the bye
        const double apq = a(p, q);
        if (std::fabs(apq) < DBL_MIN || apq * apq <= entry_tolerance) continue;
        // t = tan φ of the smaller angle, sgn(θ)/(|θ| + √(θ² + 1)) with θ = d/h,
        // d = a_qq − a_pp, h = 2 a_pq; written sgn(d) h/(|d| + √(d² + h²)), a division fewer.
        const double d = a(q, q) - a(p, p);
        const double h = 2.0 * apq;
        const double t = (d >= 0.0 ? h : -h) / (std::fabs(d) + std::sqrt(d * d + h * h));
        const double c = 1.0 / std::sqrt(t * t + 1.0);
        const auto n = static_cast<std::size_t>(rotations++);
        ps[n] = p;
        qs[n] = q;
        ts[n] = t;
        cs[n] = c;
        ss[n] = t * c;
      }
      for (int n = 0; n < rotations; ++n) {
        const auto sn = static_cast<std::size_t>(n);
        const int p = ps[sn];
        const int q = qs[sn];
        const double t = ts[sn];
        const double c = cs[sn];
        const double s = ss[sn];
        const double apq = a(p, q);
        a(p, p) -= t * apq;
        a(q, q) += t * apq;
        a(p, q) = 0.0;
        // (x, y) = (a_rp, a_rq) ← (c x − s y, s x + c y) for r ∉ {p, q}, on the upper triangle.
        for (int r = 0; r < p; ++r) {
          const double x = a(r, p);
          const double y = a(r, q);
          a(r, p) = c * x - s * y;
          a(r, q) = s * x + c * y;
        }
        for (int r = p + 1; r < q; ++r) {
          const double x = a(p, r);
          const double y = a(r, q);
          a(p, r) = c * x - s * y;
          a(r, q) = s * x + c * y;
        }
        for (int r = q + 1; r < k; ++r) {
          const double x = a(p, r);
          const double y = a(q, r);
          a(p, r) = c * x - s * y;
          a(q, r) = s * x + c * y;
        }
        for (int r = 0; r < k; ++r) {
          const double x = v(r, p);
          const double y = v(r, q);
          v(r, p) = c * x - s * y;
          v(r, q) = s * x + c * y;
        }
      }
    }
  }
  return false;
}

// ‖A‖_F² over the leading k×k block, or a negative value when an entry is not finite.
double frobenius2(const PackedMatrix& A, int k) {
  double scale = 0.0;
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < k; ++j) {
      if (!std::isfinite(A(i, j))) return -1.0;
      scale += A(i, j) * A(i, j);
    }
  }
  return scale;
}

// The sweeps stop when the off-diagonal energy is at most this fraction of ‖A‖_F²: the
// rotations' own round-off, so the eigenvalues are those of A to working precision.
constexpr double kOffDiagonalTolerance = 1e-32;

bool diagonal_finite(const PackedMatrix& a, int k, PackedVector& eigenvalues) {
  for (int i = 0; i < k; ++i) {
    eigenvalues(i) = a(i, i);
    if (!std::isfinite(eigenvalues(i))) return false;
  }
  return true;
}

}  // namespace

bool jacobi_eigen(const PackedMatrix& A, int k, PackedVector& eigenvalues,
                  PackedMatrix& eigenvectors) {
  // Cyclic Jacobi (jacobi_sweeps) from the identity: exact to working precision on small
  // symmetric matrices, with relative accuracy for the small eigenvalues of a well-scaled
  // (unit-diagonal) matrix, which is what the collinearity gate inspects. Fixed size: no
  // allocation.
  PackedMatrix a = A;
  eigenvectors.setIdentity();
  eigenvalues.setZero();
  const double scale = frobenius2(A, k);
  if (scale < 0.0) return false;
  if (scale == 0.0) return true;  // zero matrix: all eigenvalues 0
  const bool converged = jacobi_sweeps(a, k, kOffDiagonalTolerance * scale, eigenvectors);
  return diagonal_finite(a, k, eigenvalues) && converged;
}

bool jacobi_eigen_from(const PackedMatrix& A, int k, const PackedMatrix& start,
                       PackedVector& eigenvalues, PackedMatrix& eigenvectors) {
  eigenvalues.setZero();
  const double scale = frobenius2(A, k);
  if (scale <= 0.0) return false;  // not finite, or zero: the cold start's business
  // Re-orthonormalise the start (modified Gram-Schmidt): each warm solve's rotations leave VᵀV
  // off I by about 1e-15 (3.6e-12 after 4000 chained solves without it, in
  // tests/core/test_eigen_solve.cpp), and the eigenvalues of VᵀAV are those of A only to that
  // drift (Ostrowski). Every 32nd solve would do for the eigenvalues, but gated_solve's
  // formulas take V as orthonormal: doing it every 32nd solve moved a wafer-stage window
  // run's final θa by 1.6 % (while that estimator's excitation decisions were knife-edge),
  // every solve left it the cold start's to the printed digits. 0.3 µs a solve for nine.
  PackedMatrix& v = eigenvectors;
  v = start;
  for (int j = 0; j < k; ++j) {
    for (int i = 0; i < j; ++i) {
      double dot = 0.0;
      for (int r = 0; r < k; ++r) dot += v(r, i) * v(r, j);
      for (int r = 0; r < k; ++r) v(r, j) -= dot * v(r, i);
    }
    double norm2 = 0.0;
    for (int r = 0; r < k; ++r) norm2 += v(r, j) * v(r, j);
    if (!(norm2 > 0.25)) return false;  // not a basis (a column nearly in the others' span)
    const double inv = 1.0 / std::sqrt(norm2);
    for (int r = 0; r < k; ++r) v(r, j) *= inv;
  }
  // a = Vᵀ A V (its upper triangle): nearly diagonal when A is near the matrix V diagonalised.
  // Column by column, so that the inner loops run along contiguous columns.
  PackedMatrix av;
  for (int j = 0; j < k; ++j) {
    for (int r = 0; r < k; ++r) av(r, j) = 0.0;
    for (int c = 0; c < k; ++c) {
      const double vcj = v(c, j);
      for (int r = 0; r < k; ++r) av(r, j) += A(r, c) * vcj;
    }
  }
  PackedMatrix a;
  for (int j = 0; j < k; ++j) {
    for (int i = 0; i <= j; ++i) {
      double sum = 0.0;
      for (int r = 0; r < k; ++r) sum += v(r, i) * av(r, j);
      a(i, j) = sum;
    }
  }
  const bool converged = jacobi_sweeps(a, k, kOffDiagonalTolerance * scale, v);
  return diagonal_finite(a, k, eigenvalues) && converged;
}

namespace {

// The eigen-decomposition of the normalised block Rn of the excited parameters index[0..m):
// from the warm start's vectors when they belong to the same parameters, else (or when the
// warm sweeps do not converge) from the identity. Records the result as the next warm start.
bool normalised_eigen(const PackedMatrix& Rn, int m, const std::array<int, kMaxLearned>& index,
                      EigenWarmStart* warm, PackedVector& lambda, PackedMatrix& V) {
  if (warm == nullptr) return jacobi_eigen(Rn, m, lambda, V);
  bool same = warm->size == m;
  for (int a = 0; same && a < m; ++a)
    same = warm->index[static_cast<std::size_t>(a)] == index[static_cast<std::size_t>(a)];
  if (same && jacobi_eigen_from(Rn, m, warm->vectors, lambda, V)) {
    ++warm->warm_solves;
  } else {
    ++warm->cold_solves;
    if (!jacobi_eigen(Rn, m, lambda, V)) {
      warm->size = 0;
      return false;
    }
  }
  warm->vectors = V;
  warm->index = index;
  warm->size = m;
  return true;
}

// The parameters whose regressor energy R_ii is a positive normal number and not negligible
// against the largest (unexcited_ratio × max_diag), in packed order, with 1/√R_ii: the
// diagonal scaling both the gated solve and the pseudo-inverse normalise by.
struct ExcitedParameters {
  std::array<int, kMaxLearned> index{};
  std::array<double, kMaxLearned> inv_sqrt{};
  int count = 0;
};

ExcitedParameters excited_parameters(const PackedMatrix& R, int k, double unexcited_ratio,
                                     double max_diag) {
  ExcitedParameters out;
  for (int i = 0; i < k; ++i) {
    const double d = R(i, i);
    if (d >= DBL_MIN && d >= unexcited_ratio * max_diag) {
      out.index[static_cast<std::size_t>(out.count)] = i;
      out.inv_sqrt[static_cast<std::size_t>(out.count)] = 1.0 / std::sqrt(d);
      ++out.count;
    }
  }
  return out;
}

}  // namespace

GatedSolve gated_solve(const PackedMatrix& R, const PackedVector& g, int k,
                       double collinearity_tolerance, double unexcited_ratio, double error_energy,
                       std::size_t samples, double min_t, const ExcitationRule& rule,
                       EigenWarmStart* warm_start) {
  GatedSolve out;
  for (int i = 0; i < k; ++i) out.held[static_cast<std::size_t>(i)] = true;
  double max_diag = 0.0;
  for (int i = 0; i < k; ++i) {
    if (!std::isfinite(g(i))) out.finite = false;
    for (int j = 0; j < k; ++j) {
      if (!std::isfinite(R(i, j))) out.finite = false;
    }
    if (R(i, i) > max_diag) max_diag = R(i, i);
  }
  if (!out.finite || !(max_diag >= DBL_MIN)) return out;

  // Excited parameters: positive, normal regressor energy, not negligible against the
  // largest (all φᵢ are in metres, so the ratio is dimensionless and independent of the
  // move size).
  const ExcitedParameters excited = excited_parameters(R, k, unexcited_ratio, max_diag);
  const std::array<int, kMaxLearned>& index = excited.index;
  const std::array<double, kMaxLearned>& inv_sqrt = excited.inv_sqrt;
  const int m = excited.count;
  if (m == 0) return out;
  for (int a = 0; a < m; ++a)
    out.held[static_cast<std::size_t>(index[static_cast<std::size_t>(a)])] = false;

  // Normalise by the diagonal: Rn = D R D, b = D g with D = diag(R)^(-1/2). Rn is a
  // correlation matrix (unit diagonal), so the collinearity tolerance is scale-free.
  PackedMatrix Rn = PackedMatrix::Zero();
  PackedVector b = PackedVector::Zero();
  for (int a = 0; a < m; ++a) {
    const auto sa = static_cast<std::size_t>(a);
    b(a) = g(index[sa]) * inv_sqrt[sa];
    for (int c = 0; c < m; ++c) {
      const auto sc = static_cast<std::size_t>(c);
      Rn(a, c) = R(index[sa], index[sc]) * inv_sqrt[sa] * inv_sqrt[sc];
    }
    Rn(a, a) = 1.0;
  }
  PackedVector lambda;
  PackedMatrix V;
  if (!normalised_eigen(Rn, m, index, warm_start, lambda, V)) {
    out.finite = false;
    return out;
  }
  double lambda_max = 0.0;
  for (int a = 0; a < m; ++a) lambda_max = std::fmax(lambda_max, lambda(a));
  // Solve in the span of the well-determined eigen-directions; zero in the others.
  std::array<double, kMaxLearned> projection{};
  std::array<bool, kMaxLearned> keep{};
  int kept = 0;
  double explained = 0.0;  // gᵀ R⁺ g over the kept directions
  for (int j = 0; j < m; ++j) {
    const auto sj = static_cast<std::size_t>(j);
    keep[sj] = lambda(j) >= collinearity_tolerance * lambda_max && lambda(j) > 0.0;
    if (!keep[sj]) continue;
    double pj = 0.0;
    for (int a = 0; a < m; ++a) pj += V(a, j) * b(a);
    projection[sj] = pj;
    explained += pj * pj / lambda(j);
    ++kept;
  }
  double sigma2 = -1.0;
  if (samples > static_cast<std::size_t>(kept)) {
    const double rss = std::fmax(error_energy - explained, 0.0);
    sigma2 = rss / static_cast<double>(samples - static_cast<std::size_t>(kept));
    out.residual_variance = sigma2;
  }
  if (rule.max_standard_error > 0.0) {
    // Var(θ^δ_a) = σ² [R⁺]_aa = σ² D_a² Σ_{j kept} V_aj²/λ_j: the information the window holds
    // on parameter a once the other identifiable directions are accounted for, against the
    // noise. A parameter the kept directions do not reach has no finite variance: held.
    const double s2 = std::fmax(sigma2, rule.noise_variance);
    const double bound2 = rule.max_standard_error * rule.max_standard_error;
    for (int a = 0; a < m; ++a) {
      const auto sa = static_cast<std::size_t>(a);
      double inverse = 0.0;
      double reach = 0.0;
      for (int j = 0; j < m; ++j) {
        if (!keep[static_cast<std::size_t>(j)]) continue;
        inverse += V(a, j) * V(a, j) / lambda(j);
        reach += V(a, j) * V(a, j);
      }
      const double variance = s2 * inverse * inv_sqrt[sa] * inv_sqrt[sa];
      if (!(reach > 1e-12) || (s2 > 0.0 && !(variance <= bound2)))
        out.held[static_cast<std::size_t>(index[sa])] = true;
    }
  }
  if (min_t > 0.0 && sigma2 >= 0.0) {
    // The t-statistic of each direction's coefficient: c_j = p_j/λ_j with variance σ̂²/λ_j, so
    // t_j² = p_j²/(λ_j σ̂²), with σ̂² the residual variance of the fit.
    if (sigma2 > 0.0) {
      for (int j = 0; j < m; ++j) {
        const auto sj = static_cast<std::size_t>(j);
        if (!keep[sj]) continue;
        const double t2 = projection[sj] * projection[sj] / (lambda(j) * sigma2);
        if (!(t2 >= min_t * min_t)) keep[sj] = false;
      }
    }
  }
  PackedVector y = PackedVector::Zero();
  for (int j = 0; j < m; ++j) {
    const auto sj = static_cast<std::size_t>(j);
    if (!keep[sj]) continue;
    const double coefficient = projection[sj] / lambda(j);
    for (int a = 0; a < m; ++a) y(a) += V(a, j) * coefficient;
    ++out.rank;
  }
  for (int a = 0; a < m; ++a) {
    const auto sa = static_cast<std::size_t>(a);
    // A held parameter keeps its θ; the others keep their joint estimate, which accounts for
    // the held one's regressor (dropping it from the fit would bias them by the correlation).
    out.delta(index[sa]) =
        out.held[static_cast<std::size_t>(index[sa])] ? 0.0 : y(a) * inv_sqrt[sa];
    if (!std::isfinite(out.delta(index[sa]))) out.finite = false;
  }
  bool any_learns = false;
  for (int i = 0; i < k; ++i) any_learns = any_learns || !out.held[static_cast<std::size_t>(i)];
  if (!any_learns) out.rank = 0;
  if (!out.finite) {
    out.delta.setZero();
    out.rank = 0;
  }
  return out;
}

bool gated_pseudo_inverse(const PackedMatrix& R, int k, double collinearity_tolerance,
                          double unexcited_ratio, PackedMatrix& inverse) {
  inverse.setZero();
  double max_diag = 0.0;
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < k; ++j) {
      if (!std::isfinite(R(i, j))) return false;
    }
    max_diag = std::fmax(max_diag, R(i, i));
  }
  if (!(max_diag >= DBL_MIN)) return true;
  const ExcitedParameters excited = excited_parameters(R, k, unexcited_ratio, max_diag);
  const std::array<int, kMaxLearned>& index = excited.index;
  const std::array<double, kMaxLearned>& inv_sqrt = excited.inv_sqrt;
  const int m = excited.count;
  PackedMatrix Rn = PackedMatrix::Zero();
  for (int a = 0; a < m; ++a) {
    const auto sa = static_cast<std::size_t>(a);
    for (int c = 0; c < m; ++c) {
      const auto sc = static_cast<std::size_t>(c);
      Rn(a, c) = R(index[sa], index[sc]) * inv_sqrt[sa] * inv_sqrt[sc];
    }
    Rn(a, a) = 1.0;
  }
  PackedVector lambda;
  PackedMatrix V;
  if (!jacobi_eigen(Rn, m, lambda, V)) return false;
  double lambda_max = 0.0;
  for (int a = 0; a < m; ++a) lambda_max = std::fmax(lambda_max, lambda(a));
  for (int j = 0; j < m; ++j) {
    if (!(lambda(j) >= collinearity_tolerance * lambda_max && lambda(j) > 0.0)) continue;
    for (int a = 0; a < m; ++a) {
      const auto sa = static_cast<std::size_t>(a);
      for (int c = 0; c < m; ++c) {
        const auto sc = static_cast<std::size_t>(c);
        inverse(index[sa], index[sc]) +=
            inv_sqrt[sa] * V(a, j) * V(c, j) / lambda(j) * inv_sqrt[sc];
      }
    }
  }
  return inverse.allFinite();
}

WindowEstimator::WindowEstimator(int k, std::size_t window_samples)
    : k_(k), window_(window_samples) {
  if (k < 1 || k > kMaxLearned)
    throw std::invalid_argument("WindowEstimator: 1 <= k <= " + std::to_string(kMaxLearned));
  if (window_samples < 1) throw std::invalid_argument("WindowEstimator: window must be >= 1");
  ring_.assign(window_ * static_cast<std::size_t>(k_ + 1), 0.0);
}

void WindowEstimator::noalloc_push(const PackedVector& phi, double error) {
  const auto stride = static_cast<std::size_t>(k_ + 1);
  double* slot = ring_.data() + head_ * stride;
  if (count_ == window_) {
    // Subtract exactly the products that were added for the leaving sample, then add the new
    // sample's: each sum sees the same two operations in the same order as in two passes.
    const double e_old = slot[k_];
    for (int i = 0; i < k_; ++i) {
      const double old_i = slot[i];
      const double new_i = phi(i);
      CompensatedSum* row = &r_[static_cast<std::size_t>(i * kMaxLearned)];
      for (int j = 0; j <= i; ++j) {
        row[j].add(-(old_i * slot[j]));
        row[j].add(new_i * phi(j));
      }
      g_[static_cast<std::size_t>(i)].add(-(old_i * e_old));
      g_[static_cast<std::size_t>(i)].add(new_i * error);
    }
    ee_.add(-(e_old * e_old));
  } else {
    ++count_;
    for (int i = 0; i < k_; ++i) {
      const double new_i = phi(i);
      CompensatedSum* row = &r_[static_cast<std::size_t>(i * kMaxLearned)];
      for (int j = 0; j <= i; ++j) row[j].add(new_i * phi(j));
      g_[static_cast<std::size_t>(i)].add(new_i * error);
    }
  }
  ee_.add(error * error);
  for (int i = 0; i < k_; ++i) slot[i] = phi(i);
  slot[k_] = error;
  head_ = (head_ + 1 == window_) ? 0 : head_ + 1;
}

void WindowEstimator::reset() {
  for (auto& s : r_) s.reset();
  for (auto& s : g_) s.reset();
  ee_.reset();
  head_ = 0;
  count_ = 0;
  std::fill(ring_.begin(), ring_.end(), 0.0);
}

PackedMatrix WindowEstimator::gram() const {
  PackedMatrix R = PackedMatrix::Zero();
  for (int i = 0; i < k_; ++i) {
    for (int j = 0; j <= i; ++j) {
      R(i, j) = R(j, i) = r_[static_cast<std::size_t>(i * kMaxLearned + j)].value();
    }
  }
  return R;
}

PackedVector WindowEstimator::moment() const {
  PackedVector g = PackedVector::Zero();
  for (int i = 0; i < k_; ++i) g(i) = g_[static_cast<std::size_t>(i)].value();
  return g;
}

double WindowEstimator::error_energy() const {
  return ee_.value();
}

bool WindowEstimator::sums_finite() const {
  for (int i = 0; i < k_; ++i) {
    if (!std::isfinite(g_[static_cast<std::size_t>(i)].value())) return false;
    for (int j = 0; j <= i; ++j) {
      if (!std::isfinite(r_[static_cast<std::size_t>(i * kMaxLearned + j)].value())) return false;
    }
  }
  return std::isfinite(ee_.value());
}

LowpassEstimator::LowpassEstimator(int k, const PackedMatrix& gain, double horizon,
                                   double sample_time)
    : k_(k), gain_(gain) {
  if (k < 1 || k > kMaxLearned)
    throw std::invalid_argument("LowpassEstimator: 1 <= k <= " + std::to_string(kMaxLearned));
  // ω_T/(s + ω_T) with ω_T = 1/T, exact ZOH discretisation: a = exp(−Ts/T).
  a_ = std::exp(-sample_time / horizon);
  for (int i = k; i < kMaxLearned; ++i) {
    gain_.row(i).setZero();
    gain_.col(i).setZero();
  }
}

void LowpassEstimator::noalloc_push(const PackedVector& phi, double error) {
  const double w = 1.0 - a_;
  for (int i = 0; i < k_; ++i) {
    double u = 0.0;
    for (int j = 0; j < k_; ++j) u += gain_(i, j) * phi(j) * error;
    state_(i) = a_ * state_(i) + w * u;
  }
  for (int i = 0; i < k_; ++i) {
    const double wi = w * phi(i);
    for (int j = 0; j <= i; ++j) information_(i, j) = a_ * information_(i, j) + wi * phi(j);
  }
}

int LowpassEstimator::noalloc_held(const ExcitationRule& rule, double collinearity_tolerance,
                                   double unexcited_ratio,
                                   std::array<bool, kMaxLearned>& held) const {
  for (int i = 0; i < k_; ++i) held[static_cast<std::size_t>(i)] = false;
  if (!(rule.max_standard_error > 0.0 && rule.noise_variance > 0.0)) return 0;
  double max_diag = 0.0;
  for (int i = 0; i < k_; ++i) max_diag = std::fmax(max_diag, information_(i, i));
  // The parameters with information at all, and D = diag(R_T)^(−1/2) over them.
  std::array<int, kMaxLearned> index{};
  std::array<double, kMaxLearned> inv_sqrt{};
  int m = 0;
  int count = 0;
  for (int i = 0; i < k_; ++i) {
    const double d = information_(i, i);
    if (std::isfinite(d) && d >= DBL_MIN && d >= unexcited_ratio * max_diag) {
      index[static_cast<std::size_t>(m)] = i;
      inv_sqrt[static_cast<std::size_t>(m)] = 1.0 / std::sqrt(d);
      ++m;
    } else {
      held[static_cast<std::size_t>(i)] = true;
      ++count;
    }
  }
  // Cholesky factor L of M = D R_T D + τ I (unit diagonal plus the collinearity tolerance τ:
  // positive definite, and an unresolved direction's [M⁻¹]ᵢᵢ is bounded by 1/τ). Fixed size.
  PackedMatrix L = PackedMatrix::Zero();
  bool factored = true;
  for (int c = 0; c < m && factored; ++c) {
    for (int r = c; r < m; ++r) {
      const int hi = index[static_cast<std::size_t>(std::max(r, c))];
      const int lo = index[static_cast<std::size_t>(std::min(r, c))];
      double v = r == c ? 1.0 + collinearity_tolerance
                        : information_(hi, lo) * inv_sqrt[static_cast<std::size_t>(r)] *
                              inv_sqrt[static_cast<std::size_t>(c)];
      for (int j = 0; j < c; ++j) v -= L(r, j) * L(c, j);
      if (r == c) {
        if (!(v > 0.0 && std::isfinite(v))) {
          factored = false;
          break;
        }
        L(c, c) = std::sqrt(v);
      } else {
        L(r, c) = v / L(c, c);
      }
    }
  }
  // [M⁻¹]ᵢᵢ = ‖L⁻¹ eᵢ‖²: W = L⁻¹ column by column (forward substitution, lower triangular).
  PackedMatrix W = PackedMatrix::Zero();
  for (int c = 0; c < m && factored; ++c) {
    W(c, c) = 1.0 / L(c, c);
    for (int r = c + 1; r < m; ++r) {
      double v = 0.0;
      for (int j = c; j < r; ++j) v -= L(r, j) * W(j, c);
      W(r, c) = v / L(r, r);
    }
  }
  // The exponentially weighted least squares over the horizon, weights aⁿ: its covariance is
  // σ² G⁻¹ H G⁻¹ with G = Σ aⁿ φφᵀ = R_T/(1 − a) and H = Σ a²ⁿ φφᵀ ≈ R_T/(1 − a²) for an
  // excitation that varies slowly over the horizon, i.e. σ² (1 − a)/(1 + a) R_T⁻¹: the window's
  // σ² R⁺ (4.2) with (1 + a)/(1 − a) ≈ 2T/Ts samples.
  const double scale = rule.noise_variance * (1.0 - a_) / (1.0 + a_);
  const double bound2 = rule.max_standard_error * rule.max_standard_error;
  for (int c = 0; c < m; ++c) {
    double inverse = 0.0;
    for (int r = c; r < m; ++r) inverse += W(r, c) * W(r, c);
    const auto sc = static_cast<std::size_t>(c);
    const double variance = scale * inverse * inv_sqrt[sc] * inv_sqrt[sc];
    if (!factored || !(variance <= bound2)) {
      held[static_cast<std::size_t>(index[sc])] = true;
      ++count;
    }
  }
  return count;
}

}  // namespace stagectl
