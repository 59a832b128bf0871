// Training kernel for many small dropout MLPs (the CPU trainer of dropdagger.novice).
//
// Every model runs its own schedule - passes of shuffled minibatches, inverted dropout on the
// input of every weight layer, MSE or cross-entropy, L2 weight decay, Adam - independently of
// the others, one model per thread at a time. A model's result therefore depends only on its
// own data, keys and settings: it is the same trained alone or beside others, on any number
// of threads. Random numbers come from counter-based hashes (see streams.py, which defines
// the same functions for the torch trainer): no generator state, nothing shared.
//
// Compiled by trainer_native.py with the network's shape as constants:
//   -DDD_SIZES=in,h1,...,out  -DDD_BATCH=b  -DDD_CROSS_ENTROPY=0|1
// Parameter layout per model (as dropdagger.novice.model): for each layer, the weight
// (in x out, row-major) then the bias (out).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <thread>
#include <vector>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace {

constexpr int SIZES[] = {DD_SIZES};
constexpr int NL = sizeof(SIZES) / sizeof(int) - 1;  // weight layers
constexpr int B = DD_BATCH;
constexpr bool CE = DD_CROSS_ENTROPY;
constexpr int IN = SIZES[0];
constexpr int OUT = SIZES[NL];
constexpr int LABEL = CE ? 1 : OUT;

constexpr int weight_offset(int l) {
  int p = 0;
  for (int i = 0; i < l; i++) p += SIZES[i] * SIZES[i + 1] + SIZES[i + 1];
  return p;
}
constexpr int P = weight_offset(NL);
constexpr int act_offset(int l) {  // offset of layer l's input rows in the activation buffer
  int a = 0;
  for (int i = 0; i < l; i++) a += B * SIZES[i];
  return a;
}
constexpr int ACTS = act_offset(NL);                  // all layers' inputs
constexpr int pre_offset(int l) {
  int a = 0;
  for (int i = 0; i < l; i++) a += B * SIZES[i + 1];
  return a;
}
constexpr int PRES = pre_offset(NL);                  // all layers' pre-activations
constexpr int MAXW = [] { int m = 0; for (int l = 0; l < NL; l++) m = std::max(m, SIZES[l] * SIZES[l + 1]); return m; }();
constexpr int MAXA = [] { int m = 0; for (int l = 0; l <= NL; l++) m = std::max(m, SIZES[l]); return m; }();

// --- counter-based random numbers (streams.py has the same definitions) --------------------
constexpr uint32_t GOLDEN32 = 0x9E3779B9u;

inline uint64_t splitmix64(uint64_t x) {
  uint64_t z = x + 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

inline uint32_t fmix32(uint32_t h) {
  h ^= h >> 16;
  h *= 0x85EBCA6Bu;
  h ^= h >> 13;
  h *= 0xC2B2AE35u;
  return h ^ (h >> 16);
}

// The 32-bit seed of counter `c` in the stream `key` (one per step and layer, or per pass).
inline uint32_t stream_seed(uint64_t key, uint64_t c) { return (uint32_t)splitmix64(key + splitmix64(c)); }

// --- dense layers ------------------------------------------------------------------------
// GCC/Clang vector extensions: `vec` is one register of the instruction set the kernel is
// built for (DD_VARIANT, chosen by native.py from the compiler's resolved -march=native):
//   2: AVX-512, 16 floats, 32 registers;  1: AVX2 + FMA, 8 floats, 16 registers;
//   0: anything else, 4 floats (SSE, NEON), 16 registers assumed.
// Blocking only changes which sums stay in registers: every output is its bias plus the
// products in the order of k, fused, whatever the variant, so variants agree to rounding of
// the same operations.
#ifndef DD_VARIANT
#define DD_VARIANT 0
#endif
constexpr int W = DD_VARIANT == 2 ? 16 : DD_VARIANT == 1 ? 8 : 4;  // floats per register
constexpr int REGS = DD_VARIANT == 2 ? 32 : 16;                    // vector registers
typedef float vec __attribute__((vector_size(4 * W)));

template <class V>
inline V loadv(const float* p) {
  V r;
  std::memcpy(&r, p, sizeof r);
  return r;
}

template <class V>
inline void store(float* p, V v) { std::memcpy(p, &v, sizeof v); }

// C[row][n] = bias[n] + sum_k A[row * RS + k * CS] * W[k * N + n] for rows [r0, r0 + RB) and
// columns [W * J0, W * (J0 + CV)), plus the scalar columns past the last full register where
// TAIL: RB rows by CV registers of accumulators stay in registers while k runs.
template <int RB, int J0, int CV, bool TAIL, int KN, int N, int RS, int CS, bool BIAS>
inline void gemm_block(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                       float* __restrict C, int r0) {
  constexpr int NR = TAIL ? N % W : 0;
  constexpr int C0 = W * J0;
  vec acc[RB][CV > 0 ? CV : 1];
  float rest[RB][NR > 0 ? NR : 1];
#pragma GCC unroll 8
  for (int i = 0; i < RB; i++) {
#pragma GCC unroll 8
    for (int j = 0; j < CV; j++) acc[i][j] = BIAS ? loadv<vec>(bias + C0 + W * j) : (vec){};
    for (int j = 0; j < NR; j++) rest[i][j] = BIAS ? bias[N - NR + j] : 0.0f;
  }
  for (int k = 0; k < KN; k++) {
    const float* __restrict w = Wt + k * N;
    vec wv[CV > 0 ? CV : 1];
#pragma GCC unroll 8
    for (int j = 0; j < CV; j++) wv[j] = loadv<vec>(w + C0 + W * j);
#pragma GCC unroll 8
    for (int i = 0; i < RB; i++) {
      const float a = A[(r0 + i) * RS + k * CS];
#pragma GCC unroll 8
      for (int j = 0; j < CV; j++) acc[i][j] += a * wv[j];
      for (int j = 0; j < NR; j++) rest[i][j] += a * w[N - NR + j];
    }
  }
#pragma GCC unroll 8
  for (int i = 0; i < RB; i++) {
#pragma GCC unroll 8
    for (int j = 0; j < CV; j++) store(C + (r0 + i) * N + C0 + W * j, acc[i][j]);
    for (int j = 0; j < NR; j++) C[(r0 + i) * N + N - NR + j] = rest[i][j];
  }
}

// Rows [0, ROWS) of columns [W * J0, W * (J0 + CV)) (and the tail where TAIL), RB rows at a time.
template <int RB, int J0, int CV, bool TAIL, int ROWS, int KN, int N, int RS, int CS, bool BIAS>
inline void gemm_columns(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                         float* __restrict C) {
  constexpr int FULL = ROWS / RB * RB;
  for (int r = 0; r < FULL; r += RB) gemm_block<RB, J0, CV, TAIL, KN, N, RS, CS, BIAS>(A, Wt, bias, C, r);
  if constexpr (ROWS % RB > 0) gemm_block<ROWS % RB, J0, CV, TAIL, KN, N, RS, CS, BIAS>(A, Wt, bias, C, FULL);
}

// Register blocking of a product N columns wide (NV = N / W full registers), for REGS registers.
// AVX-512: every column of a row block in registers (RB rows by NV registers, 16-24
// accumulators). With 16 registers: panels of CW registers (two: 16 AVX2 columns) by RB rows
// (six), 12 accumulators, the panel's weights and a broadcast.
constexpr int NV_OF(int N) { return N / W; }
constexpr int panel(int N) { return REGS >= 32 ? NV_OF(N) : NV_OF(N) < 2 ? NV_OF(N) : 2; }
constexpr int rows_per_block(int N) {
  if (REGS >= 32) return NV_OF(N) >= 4 ? 4 : NV_OF(N) == 3 ? 5 : 8;
  const int cw = panel(N);
  const int rb = (REGS - 2 - cw) / (cw + (N % W > 0 ? 1 : 0));  // accumulators, weights, a broadcast
  return rb < 1 ? 1 : rb > 8 ? 8 : rb;
}

template <int J0, int ROWS, int KN, int N, int RS, int CS, bool BIAS>
inline void gemm_panels(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                        float* __restrict C) {
  constexpr int NV = NV_OF(N), CW = panel(N);
  constexpr int CV = NV - J0 < CW ? NV - J0 : CW;
  constexpr bool LAST = J0 + CV >= NV;
  gemm_columns<rows_per_block(N), J0, CV, LAST, ROWS, KN, N, RS, CS, BIAS>(A, Wt, bias, C);
  if constexpr (!LAST) gemm_panels<J0 + CV, ROWS, KN, N, RS, CS, BIAS>(A, Wt, bias, C);
}

// C (ROWS x N) = A . W (+ bias) for N < W (an output layer), vectorised over rows instead:
// A's element (row, k) at A[row + k * CS], W consecutive rows per register, GV registers of
// rows at a time (all of them with 32 registers).
template <int ROWS, int KN, int N, int CS, bool BIAS>
inline void gemm_narrow(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                        float* __restrict C) {
  constexpr int RV = ROWS / W;
  constexpr int FIT = (REGS - 2) / (N + 1) < 1 ? 1 : (REGS - 2) / (N + 1);
  constexpr int GV = REGS >= 32 || RV <= FIT ? (RV > 0 ? RV : 1) : FIT;
  for (int v0 = 0; v0 < RV; v0 += GV) {
    const int gv = RV - v0 < GV ? RV - v0 : GV;
    vec acc[GV][N];
    for (int v = 0; v < GV; v++)
      for (int n = 0; n < N; n++) acc[v][n] = (BIAS ? bias[n] : 0.0f) + (vec){};
    if (gv == GV) {
      for (int k = 0; k < KN; k++) {
#pragma GCC unroll 8
        for (int v = 0; v < GV; v++) {
          const vec a = loadv<vec>(A + W * (v0 + v) + k * CS);
          for (int n = 0; n < N; n++) acc[v][n] += a * Wt[k * N + n];
        }
      }
    } else {
      for (int k = 0; k < KN; k++) {
        for (int v = 0; v < gv; v++) {
          const vec a = loadv<vec>(A + W * (v0 + v) + k * CS);
          for (int n = 0; n < N; n++) acc[v][n] += a * Wt[k * N + n];
        }
      }
    }
    for (int v = 0; v < gv; v++)
      for (int n = 0; n < N; n++)
        for (int l = 0; l < W; l++) C[(W * (v0 + v) + l) * N + n] = acc[v][n][l];
  }
  for (int r = W * RV; r < ROWS; r++) {  // the rows past the last full register
    for (int n = 0; n < N; n++) {
      float total = BIAS ? bias[n] : 0.0f;
      for (int k = 0; k < KN; k++) total += A[r + k * CS] * Wt[k * N + n];
      C[r * N + n] = total;
    }
  }
}

// C (ROWS x N) = A . W (+ bias), A's element (row, k) at A[row * RS + k * CS], W (KN x N).
template <int ROWS, int KN, int N, int RS, int CS, bool BIAS>
inline void gemm(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                 float* __restrict C) {
  gemm_panels<0, ROWS, KN, N, RS, CS, BIAS>(A, Wt, bias, C);
}

// The same product for any N: narrow outputs (N < W) need A's rows contiguous (RS == 1),
// which `scratch` (KN x ROWS) provides by transposing A when they are not.
template <int ROWS, int KN, int N, int RS, int CS, bool BIAS>
inline void matmul(const float* __restrict A, const float* __restrict Wt, const float* __restrict bias,
                   float* __restrict C, float* __restrict scratch) {
  if constexpr (N >= W) {
    gemm<ROWS, KN, N, RS, CS, BIAS>(A, Wt, bias, C);
  } else if constexpr (RS == 1) {
    gemm_narrow<ROWS, KN, N, CS, BIAS>(A, Wt, bias, C);
  } else {
    for (int r = 0; r < ROWS; r++)
      for (int k = 0; k < KN; k++) scratch[k * ROWS + r] = A[r * RS + k * CS];
    gemm_narrow<ROWS, KN, N, ROWS, BIAS>(scratch, Wt, bias, C);
  }
}

template <int K, int N>
inline void transpose(const float* __restrict W, float* __restrict T) {
  for (int k = 0; k < K; k++)
    for (int n = 0; n < N; n++) T[n * K + k] = W[k * N + n];
}

// --- one model's training ------------------------------------------------------------------
struct Work {
  const float* x;       // (n, IN) normalised inputs
  const float* y;       // (n, LABEL) targets (action indices as floats for CE)
  const int64_t* boot;  // (n) bootstrap rows, or null
  int64_t n;
  int64_t total;        // Adam steps of the whole training (it stops there)
  float* params;        // (P)
  float* m;             // (P) Adam first moments
  float* v;             // (P) Adam second moments
  uint64_t mask_key, order_key;
  const float* keeps;   // (NL) 1 - each layer's dropout
};

struct Settings {
  int pass_begin, pass_end;
  float lr, b1, b2, eps, wd;
};

struct Buffers {
  float acts[ACTS];     // each layer's (masked) input
  float masks[ACTS];    // each layer's dropout scale (0 or 1/keep)
  float pres[PRES];     // each layer's pre-activation
  float grad[P];
  float dz[B * MAXA], da[B * MAXA];
  float wt[MAXW];            // a transposed weight
  float scratch[B * MAXA];   // transposed inputs of a narrow product
  std::vector<uint32_t> keys, keys2;
  std::vector<int64_t> perm, perm2;
};

// Stable argsort of 32-bit keys (two 16-bit LSD radix passes): the order of torch.argsort(stable=True).
void argsort(Buffers& buf, int64_t n) {
  buf.keys2.resize(n);
  buf.perm2.resize(n);
  buf.perm.resize(n);
  for (int64_t j = 0; j < n; j++) buf.perm[j] = j;
  uint32_t* src_k = buf.keys.data();
  uint32_t* dst_k = buf.keys2.data();
  int64_t* src_p = buf.perm.data();
  int64_t* dst_p = buf.perm2.data();
  std::vector<int64_t> count(65537);
  for (int shift = 0; shift < 32; shift += 16) {
    std::fill(count.begin(), count.end(), 0);
    for (int64_t j = 0; j < n; j++) count[((src_k[j] >> shift) & 0xFFFF) + 1]++;
    for (int d = 0; d < 65536; d++) count[d + 1] += count[d];
    for (int64_t j = 0; j < n; j++) {
      const int64_t at = count[(src_k[j] >> shift) & 0xFFFF]++;
      dst_k[at] = src_k[j];
      dst_p[at] = src_p[j];
    }
    std::swap(src_k, dst_k);
    std::swap(src_p, dst_p);
  }
  // Two passes: the sorted order is back in perm / keys.
}

// The element-wise steps between products, on pointers that alias nothing (so the compiler
// vectorises them; through `Buffers` members it kept them scalar, with a branch per element).
template <int N>
inline void relu_masked(const float* __restrict z, const float* __restrict mask, float* __restrict out) {
  for (int e = 0; e < N; e++) out[e] = (z[e] > 0.0f ? z[e] : 0.0f) * mask[e];
}

template <int N>
inline void relu_masked_grad(const float* __restrict z, const float* __restrict da, const float* __restrict mask,
                             float* __restrict dz) {
  typedef int32_t ivec __attribute__((vector_size(4 * W)));
  constexpr int FULL = N / W * W;
  for (int e = 0; e < FULL; e += W) {  // (GCC keeps the plain loop scalar: "control flow in loop")
    const vec g = loadv<vec>(da + e) * loadv<vec>(mask + e);
    store(dz + e, (vec)((ivec)g & (ivec)(loadv<vec>(z + e) > 0.0f)));  // g where z > 0, else +0
  }
  for (int e = FULL; e < N; e++) dz[e] = z[e] > 0.0f ? da[e] * mask[e] : 0.0f;
}

template <int L>
inline void forward_layer(Buffers& buf, const float* params) {
  constexpr int I = SIZES[L], O = SIZES[L + 1];
  matmul<B, I, O, I, 1, true>(buf.acts + act_offset(L), params + weight_offset(L),
                              params + weight_offset(L) + I * O, buf.pres + pre_offset(L), buf.scratch);
  if constexpr (L + 1 < NL) {
    float* next = buf.acts + act_offset(L + 1);
    relu_masked<B * O>(buf.pres + pre_offset(L), buf.masks + act_offset(L + 1), next);
    forward_layer<L + 1>(buf, params);
  }
}

template <int L>
inline void backward_layer(Buffers& buf, const float* params, float* dz) {
  constexpr int I = SIZES[L], O = SIZES[L + 1];
  float* gw = buf.grad + weight_offset(L);
  float* gb = gw + I * O;
  for (int o = 0; o < O; o++) gb[o] = 0.0f;
  for (int r = 0; r < B; r++)
    for (int o = 0; o < O; o++) gb[o] += dz[r * O + o];
  matmul<I, B, O, 1, I, false>(buf.acts + act_offset(L), dz, nullptr, gw, buf.scratch);  // dW = H^T dz
  if constexpr (L > 0) {
    // dz of the layer below: (dz . W^T) * dropout scale, where its ReLU was active.
    transpose<I, O>(params + weight_offset(L), buf.wt);
    matmul<B, O, I, O, 1, false>(dz, buf.wt, nullptr, buf.da, buf.scratch);
    relu_masked_grad<B * I>(buf.pres + pre_offset(L - 1), buf.da, buf.masks + act_offset(L), buf.dz);
    backward_layer<L - 1>(buf, params, buf.dz);
  }
}

// Each layer's dropout scales (0 or 1/keep) for counter `counter` of the stream `key`; a
// layer whose keep is 1 gets no dropout.
void fill_masks(Buffers& buf, uint64_t key, uint64_t counter, const float* keeps) {
  for (int l = 0; l < NL; l++) {
    float* mask = buf.masks + act_offset(l);
    const int count = B * SIZES[l];
    if (keeps[l] >= 1.0f) {
      std::fill(mask, mask + count, 1.0f);
      continue;
    }
    const uint32_t threshold = (uint32_t)std::min(std::floor((double)keeps[l] * 4294967296.0), 4294967295.0);
    const float scale = 1.0f / keeps[l];
    const uint32_t seed = stream_seed(key, counter * 64 + l);
    for (int e = 0; e < count; e++) mask[e] = fmix32(seed + (uint32_t)e * GOLDEN32) < threshold ? scale : 0.0f;
  }
}

// 1 / (sqrt(x) + eps) for x >= 0, one register of the build: with AVX-512, from its 14-bit
// reciprocal estimates refined by one Newton step each (relative error ~1e-7, a quarter of the
// cost of sqrt and divide); elsewhere sqrt and divide (on AVX2, its 12-bit estimates refined
// likewise were no faster).
inline vec inverse_root_plus(vec x, float eps) {
#if defined(__AVX512F__) && DD_VARIANT == 2
  const __m512 xv = _mm512_max_ps((__m512)x, _mm512_set1_ps(1e-30f));
  __m512 y = _mm512_rsqrt14_ps(xv);
  y = _mm512_mul_ps(y, _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), xv), _mm512_mul_ps(y, y),
                                        _mm512_set1_ps(1.5f)));
  const __m512 d = _mm512_fmadd_ps(xv, y, _mm512_set1_ps(eps));  // sqrt(x) + eps
  __m512 r = _mm512_rcp14_ps(d);
  r = _mm512_mul_ps(r, _mm512_fnmadd_ps(d, r, _mm512_set1_ps(2.0f)));
  return (vec)r;
#elif defined(__AVX__) && DD_VARIANT == 1
  return (vec)_mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_add_ps(_mm256_sqrt_ps((__m256)x), _mm256_set1_ps(eps)));
#else
  vec r;
  for (int i = 0; i < W; i++) r[i] = 1.0f / (std::sqrt(x[i]) + eps);
  return r;
#endif
}

// Adam with L2 weight decay added to the gradient (torch.optim.Adam's weight_decay), after
// `t` >= 1 updates.
void adam(const Work& w, const Settings& s, const float* __restrict g, int64_t t) {
  const float step_size = (float)(s.lr / (1.0 - std::pow((double)s.b1, (double)t)));
  const float inv_bc2 = (float)(1.0 / (1.0 - std::pow((double)s.b2, (double)t)));
  const float w1 = 1.0f - s.b1, w2 = 1.0f - s.b2;
  float* __restrict p = w.params;
  float* __restrict m = w.m;
  float* __restrict v = w.v;
  constexpr int FULL = P / W * W;
  for (int i = 0; i < FULL; i += W) {  // one register at a time
    const vec pi = loadv<vec>(p + i);
    const vec gi = loadv<vec>(g + i) + s.wd * pi;
    const vec mi = loadv<vec>(m + i) + w1 * (gi - loadv<vec>(m + i));
    const vec vi = loadv<vec>(v + i) + w2 * (gi * gi - loadv<vec>(v + i));
    store(m + i, mi);
    store(v + i, vi);
    store(p + i, pi - (mi * step_size) * inverse_root_plus(vi * inv_bc2, s.eps));
  }
  for (int i = FULL; i < P; i++) {
    const float gi = g[i] + s.wd * p[i];
    m[i] += w1 * (gi - m[i]);
    v[i] += w2 * (gi * gi - v[i]);
    p[i] -= (m[i] * step_size) / (std::sqrt(v[i] * inv_bc2) + s.eps);
  }
}

void train_model(Buffers& buf, const Work& w, const Settings& s) {
  const int64_t n = w.n;
  const int64_t steps = (n + B - 1) / B;
  int64_t t = (int64_t)s.pass_begin * steps;  // Adam steps already taken
  buf.keys.resize(n);
  const float* keeps = w.keeps;
  const bool dropout = std::any_of(keeps, keeps + NL, [](float k) { return k < 1.0f; });
  if (!dropout) fill_masks(buf, 0, 0, keeps);
  for (int pass = s.pass_begin; pass < s.pass_end && t < w.total; pass++) {
    const uint32_t pseed = stream_seed(w.order_key, (uint64_t)pass);
    for (int64_t j = 0; j < n; j++) buf.keys[j] = fmix32(pseed + (uint32_t)j * GOLDEN32);
    argsort(buf, n);
    for (int64_t step = 0; step < steps && t < w.total; step++, t++) {
      const int64_t lo = step * B;
      const int valid = (int)std::min<int64_t>(B, n - lo);
      if (dropout) fill_masks(buf, w.mask_key, (uint64_t)t, keeps);
      // Gather the minibatch; rows past the data are zeros with zero weight.
      float* x0 = buf.acts;
      float target[B * LABEL];
      for (int r = 0; r < B; r++) {
        if (r < valid) {
          int64_t row = buf.perm[lo + r];
          if (w.boot) row = w.boot[row];
          for (int i = 0; i < IN; i++) x0[r * IN + i] = w.x[row * IN + i] * buf.masks[r * IN + i];
          for (int i = 0; i < LABEL; i++) target[r * LABEL + i] = w.y[row * LABEL + i];
        } else {
          std::fill(x0 + r * IN, x0 + (r + 1) * IN, 0.0f);
          std::fill(target + r * LABEL, target + (r + 1) * LABEL, 0.0f);
        }
      }
      // The next minibatch's rows, shuffled over the data, are fetched into the cache while
      // this one computes (a row a few hundred bytes: cache misses were ~10% of the time).
      for (int64_t j = lo + B; j < std::min<int64_t>(lo + 2 * B, n); j++) {
        const int64_t row = w.boot ? w.boot[buf.perm[j]] : buf.perm[j];
        for (int i = 0; i < IN; i += 16) __builtin_prefetch(w.x + row * IN + i);
        __builtin_prefetch(w.x + row * IN + IN - 1);
      }
      forward_layer<0>(buf, w.params);
      // Output gradient of the mean loss over the valid rows.
      const float weight = 1.0f / (float)valid;
      const float* z = buf.pres + pre_offset(NL - 1);
      for (int r = 0; r < B; r++) {
        float* d = buf.dz + r * OUT;
        if (r >= valid) {
          std::fill(d, d + OUT, 0.0f);
          continue;
        }
        if constexpr (CE) {
          float top = z[r * OUT];
          for (int o = 1; o < OUT; o++) top = std::max(top, z[r * OUT + o]);
          float total = 0.0f;
          for (int o = 0; o < OUT; o++) total += (d[o] = std::exp(z[r * OUT + o] - top));
          for (int o = 0; o < OUT; o++) d[o] /= total;
          d[(int)target[r]] -= 1.0f;
          for (int o = 0; o < OUT; o++) d[o] *= weight;
        } else {
          const float scale = 2.0f * weight / (float)OUT;
          for (int o = 0; o < OUT; o++) d[o] = (z[r * OUT + o] - target[r * OUT + o]) * scale;
        }
      }
      backward_layer<NL - 1>(buf, w.params, buf.dz);
      adam(w, s, buf.grad, t + 1);
    }
  }
}

// Treats subnormal floats as zero on this thread while alive. Adam's moments of weights
// whose gradient vanishes (a dead ReLU) decay into subnormals, whose arithmetic is ~100x
// slower; flushing them changes an update by less than 1e-38.
struct FlushDenormals {
#if defined(__x86_64__) || defined(__i386__)
  unsigned saved = _mm_getcsr();
  FlushDenormals() { _mm_setcsr(saved | 0x8040); }  // FTZ | DAZ
  ~FlushDenormals() { _mm_setcsr(saved); }
#endif
};

}  // namespace

extern "C" {

int dd_param_count() { return P; }

// Trains `n_models` models over passes [pass_begin, pass_end), each up to its total steps,
// on `threads` threads; keeps (n_models x NL): each model's keep rate per layer.
int dd_train(int n_models, int threads, const float* const* xs, const float* const* ys, const int64_t* const* boots,
             const int64_t* counts, const int64_t* totals, float* const* params, float* const* adam_m, float* const* adam_v,
             const uint64_t* mask_keys, const uint64_t* order_keys, const float* keeps, int pass_begin,
             int pass_end, float lr, float b1, float b2, float eps, float wd) {
  const Settings s{pass_begin, pass_end, lr, b1, b2, eps, wd};
  std::atomic<int> next{0};
  auto worker = [&] {
    const FlushDenormals flush;
    Buffers* buf = new Buffers();
    for (int i = next++; i < n_models; i = next++) {
      const Work w{xs[i], ys[i], boots[i], counts[i], totals[i], params[i], adam_m[i], adam_v[i], mask_keys[i], order_keys[i],
                   keeps + (int64_t)i * NL};
      train_model(*buf, w, s);
    }
    delete buf;
  };
  threads = std::max(1, std::min(threads, n_models));
  std::vector<std::thread> pool;
  for (int k = 1; k < threads; k++) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  return 0;
}

// MC-dropout forward passes: out[i][r] (n x rows x OUT) is sample i of row r of x (rows x IN,
// normalised), drawn by member i % members (params members x P; keeps members x NL). The
// masks of sample i on block b of B rows are counter ((call * n + i) * blocks + b) of `key`.
int dd_sample(int members, int threads, const float* params, const float* keeps, const float* x, int64_t rows,
              int64_t n, uint64_t key, uint64_t call, float* out) {
  const int64_t blocks = (rows + B - 1) / B;
  const int64_t items = n * blocks;
  std::atomic<int64_t> next{0};
  auto worker = [&] {
    const FlushDenormals flush;
    Buffers* buf = new Buffers();
    float input[B * IN];
    for (int64_t item = next++; item < items; item = next++) {
      const int64_t i = item / blocks, b = item % blocks;
      const int k = (int)(i % members);
      const int64_t r0 = b * B;
      const int valid = (int)std::min<int64_t>(B, rows - r0);
      fill_masks(*buf, key, (uint64_t)((call * n + i) * blocks + b), keeps + k * NL);
      std::fill(input, input + B * IN, 0.0f);
      std::memcpy(input, x + r0 * IN, sizeof(float) * valid * IN);
      for (int e = 0; e < B * IN; e++) buf->acts[e] = input[e] * buf->masks[e];
      forward_layer<0>(*buf, params + (int64_t)k * P);
      std::memcpy(out + (i * rows + r0) * OUT, buf->pres + pre_offset(NL - 1), sizeof(float) * valid * OUT);
    }
    delete buf;
  };
  threads = (int)std::max<int64_t>(1, std::min<int64_t>(threads, items));
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; t++) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  return 0;
}

}  // extern "C"
