#include "stagectl/kinematics/axis_map.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>

namespace stagectl {

namespace {

// The identity: each axis is its drive. Copies, so that a machine of one computes exactly
// what a single axis does.
void copy_vector(const AxisMap& map, const AxisVector&, const AxisVector& in,
                 AxisVector& out) noexcept {
  for (std::size_t i = 0; i < map.size(); ++i) out[i] = in[i];
}

// The constant T: out = M in, with M one of T, T⁻¹, T⁻ᵀ, Tᵀ.
void constant_drive_positions(const AxisMap& map, const AxisVector&, const AxisVector& axes,
                              AxisVector& drives) noexcept {
  for (std::size_t d = 0; d < map.size(); ++d) {
    double p = 0.0;
    for (std::size_t a = 0; a < map.size(); ++a) p += map.drive_from_axis(d, a) * axes[a];
    drives[d] = p;
  }
}

void constant_axis_positions(const AxisMap& map, const AxisVector&, const AxisVector& drives,
                             AxisVector& axes) noexcept {
  for (std::size_t a = 0; a < map.size(); ++a) {
    double q = 0.0;
    for (std::size_t d = 0; d < map.size(); ++d) q += map.axis_from_drive(a, d) * drives[d];
    axes[a] = q;
  }
}

// f = T⁻ᵀ F: (T⁻ᵀ)_da = (T⁻¹)_ad.
void constant_drive_forces(const AxisMap& map, const AxisVector&, const AxisVector& axis_forces,
                           AxisVector& drive_forces) noexcept {
  for (std::size_t d = 0; d < map.size(); ++d) {
    double f = 0.0;
    for (std::size_t a = 0; a < map.size(); ++a) f += map.axis_from_drive(a, d) * axis_forces[a];
    drive_forces[d] = f;
  }
}

// F = Tᵀ f: (Tᵀ)_ad = T_da.
void constant_axis_forces(const AxisMap& map, const AxisVector&, const AxisVector& drive_forces,
                          AxisVector& axis_forces) noexcept {
  for (std::size_t a = 0; a < map.size(); ++a) {
    double f = 0.0;
    for (std::size_t d = 0; d < map.size(); ++d) f += map.drive_from_axis(d, a) * drive_forces[d];
    axis_forces[a] = f;
  }
}

constexpr MapKind kIdentity{"identity", copy_vector, copy_vector, copy_vector, copy_vector};
constexpr MapKind kConstant{"constant", constant_drive_positions, constant_axis_positions,
                            constant_drive_forces, constant_axis_forces};

void check_size(std::size_t n) {
  if (n < 1 || n > kMaxAxes) {
    throw std::invalid_argument("a machine has 1 to " + std::to_string(kMaxAxes) + " axes (got " +
                                std::to_string(n) + ")");
  }
}

}  // namespace

const MapKind& identity_map_kind() {
  return kIdentity;
}
const MapKind& constant_map_kind() {
  return kConstant;
}

AxisMap AxisMap::identity(std::size_t n) {
  check_size(n);
  AxisMap map(kIdentity, n);
  for (std::size_t i = 0; i < n; ++i) {
    map.t_[i * kMaxAxes + i] = 1.0;
    map.t_inv_[i * kMaxAxes + i] = 1.0;
  }
  return map;
}

AxisMap AxisMap::constant(std::size_t n, const std::vector<double>& drive_from_axis) {
  check_size(n);
  if (drive_from_axis.size() != n * n) {
    throw std::invalid_argument("must be a square " + std::to_string(n) + "x" + std::to_string(n) +
                                " matrix (got " + std::to_string(drive_from_axis.size()) +
                                " entries)");
  }
  const auto size = static_cast<Eigen::Index>(n);
  Eigen::MatrixXd t(size, size);
  for (Eigen::Index r = 0; r < size; ++r) {
    for (Eigen::Index c = 0; c < size; ++c) {
      const double x = drive_from_axis[static_cast<std::size_t>(r * size + c)];
      if (!std::isfinite(x)) {
        throw std::invalid_argument("entry [" + std::to_string(r) + "][" + std::to_string(c) +
                                    "] is not finite");
      }
      t(r, c) = x;
    }
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(t);
  const Eigen::VectorXd s = svd.singularValues();
  const double largest = s(0);
  const double smallest = s(size - 1);
  if (!(smallest > 0.0) || !(largest / smallest <= kMaxConditionNumber)) {
    const double condition = smallest > 0.0 ? largest / smallest : HUGE_VAL;
    throw std::invalid_argument(
        "must be invertible and well conditioned: condition number (largest / smallest "
        "singular value) at most " +
        std::to_string(kMaxConditionNumber) + ", got " +
        (smallest > 0.0 ? std::to_string(condition) : std::string("a singular matrix")) +
        " (singular values " + std::to_string(largest) + " .. " + std::to_string(smallest) + ")");
  }
  const Eigen::MatrixXd inv = t.inverse();
  AxisMap map(kConstant, n);
  for (Eigen::Index r = 0; r < size; ++r) {
    for (Eigen::Index c = 0; c < size; ++c) {
      map.t_[static_cast<std::size_t>(r) * kMaxAxes + static_cast<std::size_t>(c)] = t(r, c);
      map.t_inv_[static_cast<std::size_t>(r) * kMaxAxes + static_cast<std::size_t>(c)] = inv(r, c);
    }
  }
  map.condition_ = largest / smallest;
  return map;
}

}  // namespace stagectl
