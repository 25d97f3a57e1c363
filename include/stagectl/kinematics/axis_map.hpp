#pragma once
// The geometric map between a machine's logical axes and its drives (docs/machine.md).
// Drive positions from axis positions: p = T q; back: q = T⁻¹ p. Forces by virtual work
// (Fᵀ q̇ = fᵀ ṗ for every motion): F_axis = Tᵀ f_drive, so f_drive = T⁻ᵀ F_axis.
//
// A map is one row of a table of kinds (kMapKinds): identity, or a constant square T. Every
// operation is asked with the current axis positions q, so that a kind whose T(q) depends on
// the position (a gantry's centre of gravity) is one more row of the table, not a branch in
// every caller. Sizes are fixed (kMaxAxes): the rt_ functions allocate nothing, lock nothing,
// never throw. Construction (AxisMap::identity, AxisMap::constant) validates and may throw.

#include <array>
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/schema/machine_size.hpp"

namespace stagectl {

using AxisVector = std::array<double, kMaxAxes>;
// Row-major kMaxAxes × kMaxAxes; only the leading n × n block is used.
using AxisMatrix = std::array<double, kMaxAxes * kMaxAxes>;

class AxisMap;

// One kind of map: its name and what it computes. Each function gets the current axis
// positions q (the point at which a position-dependent T(q) is evaluated).
struct MapKind {
  std::string_view name;
  // p = T(q) q_new: drive positions of the axis positions `axes`.
  void (*drive_positions)(const AxisMap& map, const AxisVector& q, const AxisVector& axes,
                          AxisVector& drives) noexcept;
  // q = T(q)⁻¹ p: axis positions of the drive positions `drives`.
  void (*axis_positions)(const AxisMap& map, const AxisVector& q, const AxisVector& drives,
                         AxisVector& axes) noexcept;
  // f = T(q)⁻ᵀ F: drive forces of the axis forces.
  void (*drive_forces)(const AxisMap& map, const AxisVector& q, const AxisVector& axis_forces,
                       AxisVector& drive_forces) noexcept;
  // F = T(q)ᵀ f: axis forces of the drive forces.
  void (*axis_forces)(const AxisMap& map, const AxisVector& q, const AxisVector& drive_forces,
                      AxisVector& axis_forces) noexcept;
};

// The kinds, by name (the config's map spec names one; docs/machine.md).
const MapKind& identity_map_kind();
const MapKind& constant_map_kind();

class AxisMap {
 public:
  // The largest condition number of T accepted (2-norm): beyond it a position error of one
  // encoder count (1e-10 m) would read as axis errors near the following-error limits'
  // scale, and the forces of the inverse would be mostly rounding.
  static constexpr double kMaxConditionNumber = 1.0e6;

  // n axes, each on its own drive. Throws std::invalid_argument unless 1 ≤ n ≤ kMaxAxes.
  static AxisMap identity(std::size_t n);
  // p = T q with T given row-major (n·n entries, drive rows × axis columns). Throws
  // std::invalid_argument with what was found: not square, non-finite, singular or worse
  // conditioned than kMaxConditionNumber.
  static AxisMap constant(std::size_t n, const std::vector<double>& drive_from_axis);

  std::size_t size() const noexcept { return n_; }
  const MapKind& kind() const noexcept { return *kind_; }
  // T, T⁻¹ at the construction point (constant kinds: everywhere), row-major.
  double drive_from_axis(std::size_t drive, std::size_t axis) const noexcept {
    return t_[drive * kMaxAxes + axis];
  }
  double axis_from_drive(std::size_t axis, std::size_t drive) const noexcept {
    return t_inv_[axis * kMaxAxes + drive];
  }
  // 2-norm condition number of T.
  double condition_number() const noexcept { return condition_; }

  void rt_drive_positions(const AxisVector& q, const AxisVector& axes,
                          AxisVector& drives) const noexcept {
    kind_->drive_positions(*this, q, axes, drives);
  }
  void rt_axis_positions(const AxisVector& q, const AxisVector& drives,
                         AxisVector& axes) const noexcept {
    kind_->axis_positions(*this, q, drives, axes);
  }
  void rt_drive_forces(const AxisVector& q, const AxisVector& axis_forces,
                       AxisVector& drive_forces) const noexcept {
    kind_->drive_forces(*this, q, axis_forces, drive_forces);
  }
  void rt_axis_forces(const AxisVector& q, const AxisVector& drive_forces,
                      AxisVector& axis_forces) const noexcept {
    kind_->axis_forces(*this, q, drive_forces, axis_forces);
  }

 private:
  AxisMap(const MapKind& kind, std::size_t n) : kind_(&kind), n_(n) {}

  const MapKind* kind_;
  std::size_t n_;
  AxisMatrix t_{};
  AxisMatrix t_inv_{};
  double condition_ = 1.0;
};

}  // namespace stagectl
