// The Dubins expert's wall check (DubinsExpert._path_clear) in one compiled loop.
//
// Mirrors the numpy path step for step: samples at numpy.arange's values in windows of
// growing width, poses by dubins_paths.poses_along's chord formula, clearance to the
// axis-aligned walls as DubinsExpert._clearance_of; it only stops at a path's first failing
// sample instead of finishing its window. Built with -ffp-contract=off, so every sum and
// product rounds as numpy's does.
#include <cmath>
#include <cstdint>

namespace {

constexpr double kPi = 3.141592653589793;

// dubins_paths._advance: the chord of u metres at curvature sign / radius from heading.
inline void advance(double heading, double sign, double u, double radius, double *dx, double *dy, double *dtheta) {
  const double d = sign * u / radius;
  double y = kPi * (d / (2.0 * kPi));  // numpy.sinc(x) = sin(pi x) / (pi x), pi x = eps where 0
  if (y == 0.0) y = 2.220446049250313e-16;
  const double chord = u * (std::sin(y) / y);
  const double mid = heading + d / 2.0;
  *dx = chord * std::cos(mid);
  *dy = chord * std::sin(mid);
  *dtheta = d;
}

// The clearance (metres) of the path's sample at arc length s.
inline double sample_clearance(const double *first, const double *signs, const double *begins, double end, double s,
                               double radius, int n_walls, const double *walls) {
  s = std::fmin(std::fmax(s, 0.0), end);
  const int k = (s >= begins[1]) + (s >= begins[2]);
  double dx, dy, dtheta;
  advance(first[3 * k + 2], signs[k], s - begins[k], radius, &dx, &dy, &dtheta);
  const double x = first[3 * k] + dx, y = first[3 * k + 1] + dy;
  double nearest = INFINITY;
  for (int w = 0; w < n_walls; ++w) {
    const double *b = walls + 4 * w;  // x_min, y_min, x_max, y_max
    const double ox = std::fmax(std::fmax(b[0] - x, x - b[2]), 0.0);
    const double oy = std::fmax(std::fmax(b[1] - y, y - b[3]), 0.0);
    nearest = std::fmin(nearest, ox * ox + oy * oy);
  }
  return std::sqrt(nearest);
}

}  // namespace

extern "C" {

// ok[i] = whether path i keeps required[i] metres from the walls over its first lengths[i].
void dd_paths_clear(int n, const double *starts, const double *segments, const double *signs, const double *checked,
                    const double *required, double radius, double step, int n_walls, const double *walls,
                    uint8_t *ok) {
  for (int i = 0; i < n; ++i) {
    const double *start = starts + 3 * i, *sign = signs + 3 * i;
    double lengths[3], ends[3], begins[3], first[9];
    for (int j = 0; j < 3; ++j) lengths[j] = segments[3 * i + j] * radius;
    ends[0] = lengths[0];
    ends[1] = ends[0] + lengths[1];
    ends[2] = ends[1] + lengths[2];
    for (int j = 0; j < 3; ++j) begins[j] = ends[j] - lengths[j];
    first[0] = start[0], first[1] = start[1], first[2] = start[2];
    for (int j = 0; j < 2; ++j) {
      double dx, dy, dtheta;
      advance(first[3 * j + 2], sign[j], lengths[j], radius, &dx, &dy, &dtheta);
      first[3 * j + 3] = first[3 * j] + dx;
      first[3 * j + 4] = first[3 * j + 1] + dy;
      first[3 * j + 5] = first[3 * j + 2] + dtheta;
    }
    const double length = checked[i];
    bool clear = std::isfinite(length);
    // A sample within (clearance - required) metres of path of a checked one is clear too:
    // the clearance changes by at most the distance travelled. Those are skipped, with a
    // nanometre to spare, so the answer is the full check's.
    double lo = 0.0, width = 16 * step, safe_until = -INFINITY;
    while (clear && length >= lo) {
      const double stop = lo + width, delta = (lo + step) - lo;  // numpy.arange(lo, stop, step)
      const int64_t count = (int64_t)std::ceil((stop - lo) / step);
      for (int64_t k = 0; clear && k < count; ++k) {
        const double s = std::fmin(k == 0 ? lo : k == 1 ? lo + step : lo + (double)k * delta, length);
        if (s < safe_until) continue;
        const double margin = sample_clearance(first, sign, begins, ends[2], s, radius, n_walls, walls) - required[i];
        clear = margin >= 0.0;
        safe_until = s + margin - 1e-9;
      }
      lo = lo + width;
      width = width * 4;
    }
    ok[i] = clear;
  }
}

}  // extern "C"
