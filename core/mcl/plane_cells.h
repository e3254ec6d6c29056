// Square cells of the map plane, keyed for sorting and look-up: the binning
// that the modes of a belief (localization_state.h) and the local kernel of
// the resampling (resampling.h) share.
#ifndef FLATVPR_CORE_MCL_PLANE_CELLS_H_
#define FLATVPR_CORE_MCL_PLANE_CELLS_H_

#include <cmath>
#include <cstdint>

namespace flatvpr::mcl {

// The key of cell (ix, iy); keys of neighbouring cells differ, and the
// indices come back with CellX / CellY.
inline uint64_t CellKey(int64_t ix, int64_t iy) {
  return (static_cast<uint64_t>(ix) & 0xFFFFFFFFu) << 32 | (static_cast<uint64_t>(iy) & 0xFFFFFFFFu);
}

// The key of the cell of edge 1 / inv_cell_m holding (x_m, y_m).
inline uint64_t CellKeyOf(double x_m, double y_m, double inv_cell_m) {
  return CellKey(static_cast<int64_t>(std::floor(x_m * inv_cell_m)),
                 static_cast<int64_t>(std::floor(y_m * inv_cell_m)));
}

inline int64_t CellX(uint64_t key) { return static_cast<int32_t>(key >> 32); }
inline int64_t CellY(uint64_t key) { return static_cast<int32_t>(key & 0xFFFFFFFFu); }

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_PLANE_CELLS_H_
