// The room's lidar scan: one chipmunk segment query per ray, issued from C.
//
// The query is pymunk's own cpSpaceSegmentQueryFirst, reached through the function pointer
// pymunk's cffi module exposes, so the ranges are exactly those of the Python loop in
// tasks/room.py (Physics.lidar_loop); only the per-ray Python call is gone. The structs
// mirror chipmunk's; room.py checks their sizes against pymunk's before using this file.
#include <cstdint>

extern "C" {

struct cpVect { double x, y; };
struct cpShapeFilter { uintptr_t group; unsigned int categories, mask; };
struct cpSegmentQueryInfo { void *shape; cpVect point, normal; double alpha; };
typedef void *(*SegmentQueryFirst)(void *, cpVect, cpVect, double, cpShapeFilter, cpSegmentQueryInfo *);

int dd_struct_sizes(int which) {
  return which == 0 ? (int)sizeof(cpShapeFilter) : which == 1 ? (int)sizeof(cpSegmentQueryInfo)
                                                              : (int)__builtin_offsetof(cpSegmentQueryInfo, alpha);
}

// ranges[i] = alpha * range where ray i from (x, y) to (ends_x[i], ends_y[i]) hits a shape
// passing the filter, else range.
void dd_lidar(void *query, void *space, double x, double y, const double *ends_x, const double *ends_y, int n,
              uintptr_t group, unsigned int categories, unsigned int mask, double range, double *ranges) {
  SegmentQueryFirst first = (SegmentQueryFirst)query;
  const cpVect origin = {x, y};
  const cpShapeFilter filter = {group, categories, mask};
  cpSegmentQueryInfo info;
  for (int i = 0; i < n; ++i) {
    const cpVect end = {ends_x[i], ends_y[i]};
    ranges[i] = first(space, origin, end, 0.0, filter, &info) ? info.alpha * range : range;
  }
}

}  // extern "C"
