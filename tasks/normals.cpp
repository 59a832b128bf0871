// numpy's legacy RandomState.standard_normal for many streams in one call (tasks/batch.py).
//
// Each stream is a RandomState's MT19937, reached through the state address and next_double
// pointer numpy's bit generator exposes (`RandomState._bit_generator.ctypes`); the draws are
// numpy's legacy_gauss (the polar method) with the same operations in the same order, so the
// same numbers (tested). Built without FMA contraction (-ffp-contract=off), as numpy's are.
// Counts must be even: numpy keeps the second normal of a pair for the next call, and a
// stream with none kept (a fresh RandomState, as every episode's noise stream) drawn in even
// counts never keeps one, so nothing is lost between calls.
#include <cmath>
#include <cstdint>

extern "C" {

typedef double (*NextDouble)(void *);

void dd_legacy_normals(void *state, const void *next_double, long count, double *out) {
  const NextDouble next = (NextDouble)next_double;
  for (long i = 0; i + 1 < count; i += 2) {
    double x1, x2, r2;
    do {
      x1 = 2.0 * next(state) - 1.0;
      x2 = 2.0 * next(state) - 1.0;
      r2 = x1 * x1 + x2 * x2;
    } while (r2 >= 1.0 || r2 == 0.0);
    const double f = std::sqrt(-2.0 * std::log(r2) / r2);
    out[i] = f * x2;
    out[i + 1] = f * x1;
  }
}

// For each stream k with live[k] set: `count` normals of stream k (streams[2 k], the state,
// and streams[2 k + 1], its next_double) into out + k * stride.
void dd_many_legacy_normals(int streams_count, const uintptr_t *streams, const unsigned char *live, long count,
                            double *out, long stride) {
  for (int k = 0; k < streams_count; ++k)
    if (live[k]) dd_legacy_normals((void *)streams[2 * k], (const void *)streams[2 * k + 1], count, out + stride * k);
}

}  // extern "C"
