#pragma once
// Which rows of the basis table a listing shows: status, metrics, the trace's θ columns, the
// run summaries, and the state file (docs/state.md). One rule for all of them. Any thread.

#include "stagectl/control/basis.hpp"
#include "stagectl/control/feedforward.hpp"

namespace stagectl {

// The papers' four bases (velocity to snap) always, any other basis when it is learned or its
// θ is not 0. An unlisted basis is 0 and never learns, so leaving it out loses nothing, and a
// configuration of the papers' bases lists, and writes state files, as before the basis table.
inline BasisVector<bool> listed_bases(const BasisVector<bool>& learned, const Theta& theta) {
  BasisVector<bool> listed{};
  for (std::size_t i = 0; i < listed.size(); ++i)
    listed[i] = i <= static_cast<std::size_t>(Basis::kSnap) || learned[i] || theta[i] != 0.0;
  return listed;
}

}  // namespace stagectl
