// The room's hot paths in C: a control step of the car and a lidar scan, through chipmunk.
//
// Every chipmunk call is pymunk's own, reached through the function pointers pymunk's cffi
// module exposes (the same library, the same functions, the same order), so a step and a
// scan here are exactly those of the Python code in tasks/room.py (Physics._step_python,
// Physics.lidar_loop); only the Python between the calls is gone. The structs mirror
// chipmunk's; room.py checks their sizes against pymunk's before using this file, and the
// tests compare both paths bit for bit. Built without FMA contraction (-ffp-contract=off),
// so each expression rounds as Python's does.
#include <cmath>
#include <cstdint>

extern "C" {

struct cpVect { double x, y; };
struct cpShapeFilter { uintptr_t group; unsigned int categories, mask; };
struct cpSegmentQueryInfo { void *shape; cpVect point, normal; double alpha; };
typedef void *(*SegmentQueryFirst)(void *, cpVect, cpVect, double, cpShapeFilter, cpSegmentQueryInfo *);
typedef void (*SetVect)(void *, cpVect);
typedef void (*SetDouble)(void *, double);
typedef void (*Reindex)(void *, void *);

// handles[]: chipmunk's functions, the space, the car's body, the walls-only filter.
enum { QUERY, SET_VELOCITY, SET_ANGULAR_VELOCITY, SET_POSITION, SET_ANGLE, SPACE_STEP, REINDEX, SPACE, BODY,
       GROUP, CATEGORIES, MASK, N_HANDLES };
// params[]: the room's numbers; the walls' boxes (x_min, y_min, x_max, y_max) from WALLS on.
enum { SPEED, DT, RADIUS, SIZE, EXIT_LOW, EXIT_HIGH, BOUNDARY, TOLERANCE, RANGE, N_RAYS, N_WALLS, WALLS };
// state[]: the pose x, y, heading. An episode's flags travel as bits: 1 crashed, 2 exited.
enum { X, Y, HEADING };
enum { CRASHED = 1, EXITED = 2 };

int dd_struct_sizes(int which) {
  return which == 0 ? (int)sizeof(cpShapeFilter) : which == 1 ? (int)sizeof(cpSegmentQueryInfo)
       : which == 2 ? (int)__builtin_offsetof(cpSegmentQueryInfo, alpha) : which == 3 ? (int)N_HANDLES : (int)WALLS;
}

static cpShapeFilter walls_only(const uintptr_t *h) {
  return cpShapeFilter{h[GROUP], (unsigned int)h[CATEGORIES], (unsigned int)h[MASK]};
}

// room.py's _chord: the chord of the arc over dt at angular velocity omega.
static void chord(double heading, double omega, double speed, double dt, double *dx, double *dy) {
  const double half = omega * dt / 2;
  const double length = speed * dt * (half != 0.0 ? std::sin(half) / half : 1.0);
  *dx = length * std::cos(heading + half);
  *dy = length * std::sin(heading + half);
}

// room.py's wrap_angle: (angle + pi) % (2 pi) - pi with Python's (and numpy's) float modulo.
static double wrap(double angle) {
  const double period = 2 * M_PI;
  double mod = std::fmod(angle + M_PI, period);
  if (mod != 0.0) {
    if (mod < 0) mod += period;
  } else {
    mod = std::copysign(0.0, period);
  }
  return mod - M_PI;
}

static double wall_distance(const double *p, double x, double y) {
  double nearest = INFINITY;
  for (int i = 0; i < (int)p[N_WALLS]; ++i) {
    const double *w = p + WALLS + 4 * i;
    const double dx = std::fmax(std::fmax(w[0] - x, x - w[2]), 0.0);
    const double dy = std::fmax(std::fmax(w[1] - y, y - w[3]), 0.0);
    nearest = std::fmin(nearest, std::hypot(dx, dy));
  }
  return nearest;
}

// room.py's _swept_hits_wall: the disc swept along the arc from (x, y, heading), as chords.
static bool swept_hits_wall(const uintptr_t *h, const double *p, double x, double y, double heading, double omega) {
  const double speed = p[SPEED], dt = p[DT], radius = p[RADIUS], size = p[SIZE];
  const double reach = speed * dt + radius + 1e-6;
  const double boundary = std::fmin(std::fmin(std::fabs(x), std::fabs(x - size)),
                                    std::fmin(std::fabs(y), std::fabs(y - size)));
  if ((p[BOUNDARY] != 0.0 && boundary > reach) || wall_distance(p, x, y) > reach) return false;
  const double bulge = speed * dt * std::fabs(omega) * dt / 8;
  const double count = std::ceil(std::sqrt(bulge / p[TOLERANCE]));
  const long pieces = count > 1 ? (long)count : 1;
  const double piece = dt / (double)pieces;
  const SegmentQueryFirst query = (SegmentQueryFirst)h[QUERY];
  cpSegmentQueryInfo info;
  for (long i = 0; i < pieces; ++i) {
    double dx, dy;
    chord(heading, omega, speed, piece, &dx, &dy);
    if (query((void *)h[SPACE], cpVect{x, y}, cpVect{x + dx, y + dy}, radius, walls_only(h), &info)) return true;
    x = x + dx;
    y = y + dy;
    heading = heading + omega * piece;
  }
  return false;
}

// One control step of room.py's Physics.step: the body driven along the arc's chord, the
// space stepped, the body snapped to the exact end pose, the sweep and the exit test; takes
// and returns the episode's flags.
int dd_room_step(const uintptr_t *h, const double *p, double *s, double omega, int flags) {
  const double dt = p[DT], x = s[X], y = s[Y], heading = s[HEADING];
  double dx, dy;
  chord(heading, omega, p[SPEED], dt, &dx, &dy);
  const double end_x = x + dx, end_y = y + dy, end_heading = wrap(heading + omega * dt);
  void *space = (void *)h[SPACE], *body = (void *)h[BODY];
  ((SetVect)h[SET_VELOCITY])(body, cpVect{(end_x - x) / dt, (end_y - y) / dt});
  ((SetDouble)h[SET_ANGULAR_VELOCITY])(body, omega);
  ((SetDouble)h[SPACE_STEP])(space, dt);
  s[X] = end_x;
  s[Y] = end_y;
  s[HEADING] = end_heading;
  ((SetVect)h[SET_POSITION])(body, cpVect{end_x, end_y});
  ((SetDouble)h[SET_ANGLE])(body, end_heading);
  ((SetVect)h[SET_VELOCITY])(body, cpVect{0.0, 0.0});
  ((SetDouble)h[SET_ANGULAR_VELOCITY])(body, 0.0);
  ((Reindex)h[REINDEX])(space, body);
  if (!(flags & CRASHED) && swept_hits_wall(h, p, x, y, heading, omega)) flags |= CRASHED;
  if (!(flags & (EXITED | CRASHED)) && end_y > p[SIZE] && p[EXIT_LOW] < end_x && end_x < p[EXIT_HIGH])
    flags |= EXITED;
  return flags;
}

// room.py's Physics.lidar: ranges[i] = alpha * range where ray i, at ray_angles[i] from the
// heading, hits a wall within range, else range.
static double ray(const uintptr_t *h, double x, double y, double angle, double range) {
  cpSegmentQueryInfo info;
  const cpVect end = {x + range * std::cos(angle), y + range * std::sin(angle)};
  return ((SegmentQueryFirst)h[QUERY])((void *)h[SPACE], cpVect{x, y}, end, 0.0, walls_only(h), &info)
             ? info.alpha * range : range;
}

void dd_room_lidar(const uintptr_t *h, const double *p, const double *s, const double *ray_angles, double *ranges) {
  for (int i = 0; i < (int)p[N_RAYS]; ++i) ranges[i] = ray(h, s[X], s[Y], ray_angles[i] + s[HEADING], p[RANGE]);
}

// room.py's noisy_lidar of the scan: clip(sigma_1 z1 + (1 + sigma_2 z2) x, 0, range) with the
// draws z = (z1 row, z2 row) made in Python, clipped as numpy's maximum and minimum do.
void dd_room_noisy_lidar(const uintptr_t *h, const double *p, const double *s, const double *ray_angles,
                         const double *z, double sigma_1, double sigma_2, double *ranges) {
  const int n = (int)p[N_RAYS];
  for (int i = 0; i < n; ++i) {
    const double clean = ray(h, s[X], s[Y], ray_angles[i] + s[HEADING], p[RANGE]);
    const double value = sigma_1 * z[i] + (1.0 + sigma_2 * z[n + i]) * clean;
    const double low = value >= 0.0 ? value : 0.0;
    ranges[i] = low <= p[RANGE] ? low : p[RANGE];
  }
}

// Many rooms at once (tasks/batch.py): for each room k with live[k] set, one dd_room_step at
// omegas[k] on flags[k], then the noisy scan with its draws z + 2 n k into ranges + n k and
// the pose into poses + 3 k. rooms[3 k .. 3 k + 2] are room k's (handles, params, state)
// addresses. One call for the whole batch: ctypes' overhead per call is what a room's
// Python step spent most of its time in.
void dd_rooms_step(int count, const uintptr_t *rooms, const unsigned char *live, const double *omegas, int *flags,
                   const double *ray_angles, const double *z, double sigma_1, double sigma_2, double *ranges,
                   double *poses) {
  for (int k = 0; k < count; ++k) {
    if (!live[k]) continue;
    const uintptr_t *room = rooms + 3 * k;
    const uintptr_t *h = (const uintptr_t *)room[0];
    const double *p = (const double *)room[1];
    double *s = (double *)room[2];
    const long n = (long)p[N_RAYS];
    flags[k] = dd_room_step(h, p, s, omegas[k], flags[k]);
    dd_room_noisy_lidar(h, p, s, ray_angles, z + 2 * n * k, sigma_1, sigma_2, ranges + n * k);
    for (int i = 0; i < 3; ++i) poses[3 * k + i] = s[i];
  }
}

}  // extern "C"
