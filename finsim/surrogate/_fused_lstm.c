/* Fused LSTM cell kernel for finsim's mean-thrust path (finsim/surrogate/fused.py).
 *
 * One thread, float32, no allocation: the caller owns every buffer (fused.py keeps one
 * per batch size). Per step t:
 *
 * 1. Gate pre-activations, one column block at a time (80 columns, 5 vectors): for
 *    every 4 gaits the 20 accumulators stay in registers through the whole K = 100
 *    recurrent product h_{t-1} @ W_hh^T, and the block's weights (K x 80 floats, 32 kB)
 *    stay in L1 while all gaits use them. The input projection is the accumulators'
 *    start value: base[b] = bias + static[b] @ W_static (once per call: the static
 *    kinematics are constant over the cycle) plus stroke_t W_stroke + pitch_t W_pitch.
 * 2. Per gait, the gates, the cell update, h_t and the running sum of h, 16 units per
 *    vector, in place (c) or into the other h buffer (double buffering).
 *
 * After the 50 steps the head is applied to the mean hidden state.
 *
 * Layout (set up by fused.py): GP columns (4K rounded up to whole 80-column blocks,
 * zero beyond 4K), gate j of unit u at column j K + u, gates in the order i, f, o, g;
 * the i, f and o columns (weights and bias) are pre-scaled by 1/2, exact in binary, so
 * sigmoid(x) = 0.5 tanh(x / 2) + 0.5 needs no multiply. h, c and the sum of h have
 * rows of HP = K rounded up to 16; lanes K .. HP-1 hold finite scratch that the
 * recurrent product (k < K) and the head (u < K) never read.
 *
 * tanh is the rational approximation of Eigen (generic_fast_tanh_float, max abs error
 * 3.4e-7 against float64 tanh; Eigen's tiny-|x| branch dropped: its relative error there
 * is 1.3e-7), the reciprocal by rcp14 plus a Newton step where AVX-512 is there.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#define VL 16
typedef float v16 __attribute__((vector_size(64)));
typedef float v16u __attribute__((vector_size(64), aligned(4), may_alias));  /* unaligned loads/stores */
typedef int vi16 __attribute__((vector_size(64)));

/* m ? a : b lane by lane (m from a vector comparison: all ones or zero); C has no vector ?: */
static inline v16 sel(vi16 m, v16 a, v16 b) { return (v16)(((vi16)a & m) | ((vi16)b & ~m)); }

static inline v16 ld(const float *p) { return *(const v16u *)p; }
static inline void st(float *p, v16 v) { *(v16u *)p = v; }
static inline v16 splat(float x) { return (v16){x, x, x, x, x, x, x, x, x, x, x, x, x, x, x, x}; }

#if defined(__AVX512F__)
static inline v16 vmin(v16 a, v16 b) { return (v16)_mm512_min_ps((__m512)a, (__m512)b); }
static inline v16 vmax(v16 a, v16 b) { return (v16)_mm512_max_ps((__m512)a, (__m512)b); }
/* 1 / q: the 14-bit reciprocal estimate and one Newton step (~1 ulp; vdivps is ~3x slower) */
static inline v16 vrecip(v16 q) {
  const v16 r = (v16)_mm512_rcp14_ps((__m512)q);
  return r * (splat(2.0f) - q * r);
}
#else
static inline v16 vmin(v16 a, v16 b) { return sel(a < b, a, b); }
static inline v16 vmax(v16 a, v16 b) { return sel(a > b, a, b); }
static inline v16 vrecip(v16 q) { return splat(1.0f) / q; }
#endif

static inline v16 vtanh(v16 x) {
  x = vmax(vmin(x, splat(7.90531110763549805f)), splat(-7.90531110763549805f));
  const v16 x2 = x * x;
  v16 p = x2 * splat(-2.76076847742355e-16f) + splat(2.00018790482477e-13f);
  p = p * x2 + splat(-8.60467152213735e-11f);
  p = p * x2 + splat(5.12229709037114e-08f);
  p = p * x2 + splat(1.48572235717979e-05f);
  p = p * x2 + splat(6.37261928875436e-04f);
  p = p * x2 + splat(4.89352455891786e-03f);
  p = x * p;
  v16 q = x2 * splat(1.19825839466702e-06f) + splat(1.18534705686654e-04f);
  q = q * x2 + splat(2.26843463243900e-03f);
  q = q * x2 + splat(4.89352518554385e-03f);
  return p * vrecip(q);  /* q >= 4.89e-3: no division by zero */
}

static inline v16 half_sigmoid(v16 x_half) { return splat(0.5f) * vtanh(x_half) + splat(0.5f); }

#if defined(__AVX512F__)
/* 4 floats at p, p + stride, ... of ng (1..4) rows in lanes 0-3, 4-7, ...; zero lanes beyond */
static inline v16 tails4(const float *p, int stride, int ng) {
  __m512 v = _mm512_insertf32x4(_mm512_setzero_ps(), _mm_loadu_ps(p), 0);
  if (ng > 1) v = _mm512_insertf32x4(v, _mm_loadu_ps(p + stride), 1);
  if (ng > 2) v = _mm512_insertf32x4(v, _mm_loadu_ps(p + 2 * stride), 2);
  if (ng > 3) v = _mm512_insertf32x4(v, _mm_loadu_ps(p + 3 * stride), 3);
  return (v16)v;
}

/* the inverse: lanes 4 j .. 4 j + 3 to p + j stride, for j < ng */
static inline void untails4(float *p, int stride, int ng, v16 x) {
  const __m512 v = (__m512)x;
  _mm_storeu_ps(p, _mm512_extractf32x4_ps(v, 0));
  if (ng > 1) _mm_storeu_ps(p + stride, _mm512_extractf32x4_ps(v, 1));
  if (ng > 2) _mm_storeu_ps(p + 2 * stride, _mm512_extractf32x4_ps(v, 2));
  if (ng > 3) _mm_storeu_ps(p + 3 * stride, _mm512_extractf32x4_ps(v, 3));
}
#endif

#define NV 5           /* vectors per column block */
#define CB (NV * VL)   /* columns per block */

/* accumulators of gait b over columns col .. col + CB - 1: base + stroke_t w_s + pitch_t w_p */
#define INIT(r, b)                                                                        \
  const v16 s##r = splat((float)stroke[(size_t)(b) * 50 + t]);                            \
  const v16 p##r = splat((float)pitch[(size_t)(b) * 50 + t]);                             \
  const float *bs##r = base + (size_t)(b) * GP + col;                                     \
  v16 a##r##0 = ld(bs##r) + s##r * ld(wx + col) + p##r * ld(wx + GP + col);               \
  v16 a##r##1 = ld(bs##r + 16) + s##r * ld(wx + col + 16) + p##r * ld(wx + GP + col + 16); \
  v16 a##r##2 = ld(bs##r + 32) + s##r * ld(wx + col + 32) + p##r * ld(wx + GP + col + 32); \
  v16 a##r##3 = ld(bs##r + 48) + s##r * ld(wx + col + 48) + p##r * ld(wx + GP + col + 48); \
  v16 a##r##4 = ld(bs##r + 64) + s##r * ld(wx + col + 64) + p##r * ld(wx + GP + col + 64); \
  const float *hp##r = hprev + (size_t)(b) * HP

#define FMA(r)                       \
  do {                               \
    const v16 hk = splat(hp##r[k]);  \
    a##r##0 += hk * w0;              \
    a##r##1 += hk * w1;              \
    a##r##2 += hk * w2;              \
    a##r##3 += hk * w3;              \
    a##r##4 += hk * w4;              \
  } while (0)

#define STORE(r, b)                                 \
  do {                                              \
    float *o = gates + (size_t)(b) * GP + col;      \
    st(o, a##r##0);                                 \
    st(o + 16, a##r##1);                            \
    st(o + 32, a##r##2);                            \
    st(o + 48, a##r##3);                            \
    st(o + 64, a##r##4);                            \
  } while (0)

#define WEIGHTS                                                                 \
  const float *w = blk + (size_t)k * GP;                                        \
  const v16 w0 = ld(w), w1 = ld(w + 16), w2 = ld(w + 32), w3 = ld(w + 48), w4 = ld(w + 64)

/* pre-activations of column block col for gaits b .. b+3 (they share every weight load) */
static void preact4(int col, int b, int t, int K, int GP, int HP, const float *whh, const float *wx,
                    const float *base, const double *stroke, const double *pitch, const float *hprev,
                    float *gates) {
  const float *blk = whh + col;
  INIT(0, b);
  INIT(1, b + 1);
  INIT(2, b + 2);
  INIT(3, b + 3);
  for (int k = 0; k < K; k++) {
    WEIGHTS;
    FMA(0);
    FMA(1);
    FMA(2);
    FMA(3);
  }
  STORE(0, b);
  STORE(1, b + 1);
  STORE(2, b + 2);
  STORE(3, b + 3);
}

/* the same for the batch remainder of 3, 2 or 1 gaits (the weights still come from L1) */
static void preact3(int col, int b, int t, int K, int GP, int HP, const float *whh, const float *wx,
                    const float *base, const double *stroke, const double *pitch, const float *hprev,
                    float *gates) {
  const float *blk = whh + col;
  INIT(0, b);
  INIT(1, b + 1);
  INIT(2, b + 2);
  for (int k = 0; k < K; k++) {
    WEIGHTS;
    FMA(0);
    FMA(1);
    FMA(2);
  }
  STORE(0, b);
  STORE(1, b + 1);
  STORE(2, b + 2);
}

static void preact2(int col, int b, int t, int K, int GP, int HP, const float *whh, const float *wx,
                    const float *base, const double *stroke, const double *pitch, const float *hprev,
                    float *gates) {
  const float *blk = whh + col;
  INIT(0, b);
  INIT(1, b + 1);
  for (int k = 0; k < K; k++) {
    WEIGHTS;
    FMA(0);
    FMA(1);
  }
  STORE(0, b);
  STORE(1, b + 1);
}

static void preact1(int col, int b, int t, int K, int GP, int HP, const float *whh, const float *wx,
                    const float *base, const double *stroke, const double *pitch, const float *hprev,
                    float *gates) {
  const float *blk = whh + col;
  INIT(0, b);
  for (int k = 0; k < K; k++) {
    WEIGHTS;
    FMA(0);
  }
  STORE(0, b);
}

/* A batch of one gait over WIDE columns (25 accumulators: 25 of the 32 vector registers):
 * row k of W_hh is then read as one contiguous run, the pattern the hardware prefetcher
 * streams best from L2 (one gait reuses no weight, so the 80-column blocks buy nothing). */
#define WIDE_NV 25
#define WIDE (WIDE_NV * VL)
static void preact1_wide(int col, int b, int t, int K, int GP, int HP, const float *whh, const float *wx,
                         const float *base, const double *stroke, const double *pitch, const float *hprev,
                         float *gates) {
  const float *blk = whh + col;
  const v16 s = splat((float)stroke[(size_t)b * 50 + t]), p = splat((float)pitch[(size_t)b * 50 + t]);
  const float *bs = base + (size_t)b * GP + col, *hp = hprev + (size_t)b * HP;
  v16 a[WIDE_NV];
#pragma GCC unroll 25
  for (int j = 0; j < WIDE_NV; j++) a[j] = ld(bs + VL * j) + s * ld(wx + col + VL * j) + p * ld(wx + GP + col + VL * j);
  for (int k = 0; k < K; k++) {
    const float *w = blk + (size_t)k * GP;
    const v16 hk = splat(hp[k]);
#pragma GCC unroll 25
    for (int j = 0; j < WIDE_NV; j++) a[j] += hk * ld(w + VL * j);
  }
  float *o = gates + (size_t)b * GP + col;
#pragma GCC unroll 25
  for (int j = 0; j < WIDE_NV; j++) st(o + VL * j, a[j]);
}

/* The whole cycle for n gaits: out[b] = b_head + w_head . mean_t h_t[b]. */
static void lstm_mean(int n, int K, int GP, const float *whh, const float *wx, const float *ws,
                      const float *bias, const float *whead, float bhead, const double *gaits,
                      const double *stroke, const double *pitch, float *work, double *out) {
  const int HP = (K + VL - 1) / VL * VL;
  float *base = work, *gates = base + (size_t)n * GP;
  float *h0 = gates + (size_t)n * GP + VL, *h1 = h0 + (size_t)n * HP;
  float *c = h1 + (size_t)n * HP, *hsum = c + (size_t)n * HP;
  for (int b = 0; b < n; b++) {
    float *row = base + (size_t)b * GP;
    const float g0 = (float)gaits[4 * b], g1 = (float)gaits[4 * b + 1];
    const float g2 = (float)gaits[4 * b + 2], g3 = (float)gaits[4 * b + 3];
    for (int j = 0; j < GP; j++)
      row[j] = bias[j] + g0 * ws[j] + g1 * ws[GP + j] + g2 * ws[2 * GP + j] + g3 * ws[3 * GP + j];
  }
  memset(gates + (size_t)n * GP, 0, sizeof(float) * VL);  /* read past the last row's g gate */
  memset(h0, 0, sizeof(float) * (size_t)n * HP * 4);      /* h0, h1, c, hsum */
#if defined(__AVX512F__)
  const int u_vec = K % VL && K % VL <= 4 ? K / VL * VL : K;  /* units in whole vectors per gait */
#else
  const int u_vec = K;
#endif
  for (int t = 0; t < 50; t++) {
    const float *hprev = (t & 1) ? h1 : h0;
    float *hnext = (t & 1) ? h0 : h1;
    /* h_0 = 0: the first step's recurrent product adds only zero products (a + 0 w = a; at
     * most the sign of an exactly zero pre-activation, which no gate or sum can show), so it
     * is skipped: Kt = 0 at t = 0 */
    const int Kt = t ? K : 0;
    if (n == 1 && GP % WIDE == 0) {
      for (int col = 0; col < GP; col += WIDE)
        preact1_wide(col, 0, t, Kt, GP, HP, whh, wx, base, stroke, pitch, hprev, gates);
    } else {
      const int n4 = n / 4 * 4;
      for (int col = 0; col < GP; col += CB) {
        for (int b = 0; b < n4; b += 4) preact4(col, b, t, Kt, GP, HP, whh, wx, base, stroke, pitch, hprev, gates);
        switch (n - n4) {
          case 3: preact3(col, n4, t, Kt, GP, HP, whh, wx, base, stroke, pitch, hprev, gates); break;
          case 2: preact2(col, n4, t, Kt, GP, HP, whh, wx, base, stroke, pitch, hprev, gates); break;
          case 1: preact1(col, n4, t, Kt, GP, HP, whh, wx, base, stroke, pitch, hprev, gates); break;
          default: break;
        }
      }
    }
    for (int b = 0; b < n; b++) {
      const float *a = gates + (size_t)b * GP;
      const size_t r = (size_t)b * HP;
      for (int u = 0; u < u_vec; u += VL) {
        const v16 cn = half_sigmoid(ld(a + K + u)) * ld(c + r + u)
                       + half_sigmoid(ld(a + u)) * vtanh(ld(a + 3 * K + u));
        st(c + r + u, cn);
        const v16 hn = half_sigmoid(ld(a + 2 * K + u)) * vtanh(cn);
        st(hnext + r + u, hn);
        st(hsum + r + u, ld(hsum + r + u) + hn);
      }
    }
#if defined(__AVX512F__)
    /* The last K - u_vec (<= 4) units of 4 gaits in one vector (lanes 4 j .. 4 j + 3: gait
     * b0 + j), the same lane arithmetic as above; lanes K .. HP - 1 are then never written. */
    if (u_vec < K) {
      for (int b0 = 0; b0 < n; b0 += 4) {
        const int ng = n - b0 < 4 ? n - b0 : 4;
        const v16 gi = tails4(gates + (size_t)b0 * GP + u_vec, GP, ng);
        const v16 gf = tails4(gates + (size_t)b0 * GP + K + u_vec, GP, ng);
        const v16 go = tails4(gates + (size_t)b0 * GP + 2 * K + u_vec, GP, ng);
        const v16 gg = tails4(gates + (size_t)b0 * GP + 3 * K + u_vec, GP, ng);
        const size_t r = (size_t)b0 * HP + u_vec;
        const v16 cn = half_sigmoid(gf) * tails4(c + r, HP, ng) + half_sigmoid(gi) * vtanh(gg);
        const v16 hn = half_sigmoid(go) * vtanh(cn);
        const v16 hs = tails4(hsum + r, HP, ng) + hn;
        untails4(c + r, HP, ng, cn);
        untails4(hnext + r, HP, ng, hn);
        untails4(hsum + r, HP, ng, hs);
      }
    }
#endif
  }
  for (int b = 0; b < n; b++) {
    float acc = 0.0f;
    for (int u = 0; u < K; u++) acc += whead[u] * hsum[(size_t)b * HP + u];
    out[b] = (double)(acc / 50.0f + bhead);
  }
}

/* Motor angle histories at the 50 samples, the arithmetic of MotorAngles50 in infer.py term
 * for term (float64, no FMA contraction: the same bits as its numpy expressions). */
static inline double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static inline double rem1(double x) { /* numpy's x % 1.0 */
  double m = fmod(x, 1.0);
  if (m != 0.0) {
    if (m < 0.0) m += 1.0;
  } else {
    m = 0.0;
  }
  return m;
}

__attribute__((optimize("fp-contract=off"))) static void motor_angles(
    int n, const double *gaits, const double *s50, const double *prow, int na, int nf, int nph, double amp0,
    double f0, double step_a, double step_f, double *stroke, double *pitch) {
  for (int b = 0; b < n; b++) {
    const double *g = gaits + 4 * (size_t)b;
    const double jf = clip((g[2] - f0) / step_f, 0.0, (double)(nf - 1) - 1e-9);
    const int j0 = (int)jf;
    const double wf = jf - j0;
    double ia = clip((g[0] - amp0) / step_a, 0.0, (double)(na - 1) - 1e-9);
    int i0 = (int)ia;
    double wa = ia - i0;
    size_t k = (size_t)i0 * nf + j0;
    const double *r00 = s50 + k * 50, *r01 = r00 + 50, *r10 = r00 + (size_t)nf * 50, *r11 = r10 + 50;
    for (int j = 0; j < 50; j++)
      stroke[(size_t)b * 50 + j] = (1 - wa) * ((1 - wf) * r00[j] + wf * r01[j]) + wa * ((1 - wf) * r10[j] + wf * r11[j]);
    ia = clip((g[1] - amp0) / step_a, 0.0, (double)(na - 1) - 1e-9);
    i0 = (int)ia;
    wa = ia - i0;
    k = (size_t)i0 * nf + j0;
    const double *q00 = prow + k * nph, *q01 = q00 + nph, *q10 = q00 + (size_t)nf * nph, *q11 = q10 + nph;
    for (int j = 0; j < 50; j++) {
      const double p = rem1((double)j / 50.0 + g[3]) * nph;
      const int k0 = (int)p % nph, k1 = (k0 + 1) % nph;
      const double wp = p - floor(p);
      const double v0 = (1 - wa) * ((1 - wf) * q00[k0] + wf * q01[k0]) + wa * ((1 - wf) * q10[k0] + wf * q11[k0]);
      const double v1 = (1 - wa) * ((1 - wf) * q00[k1] + wf * q01[k1]) + wa * ((1 - wf) * q10[k1] + wf * q11[k1]);
      pitch[(size_t)b * 50 + j] = v0 * (1 - wp) + v1 * wp;
    }
  }
}

static int need(Py_buffer *v, Py_ssize_t nbytes, const char *name) {
  if (v->len < nbytes || !PyBuffer_IsContiguous(v, 'C')) {
    PyErr_Format(PyExc_ValueError, "%s: need a C-contiguous buffer of at least %zd bytes, got %zd",
                 name, nbytes, v->len);
    return 0;
  }
  return 1;
}

static PyObject *py_lstm_mean(PyObject *self, PyObject *args) {
  int n, K, GP;
  float bhead;
  Py_buffer whh, wx, ws, bias, whead, gaits, stroke, pitch, work, out;
  if (!PyArg_ParseTuple(args, "iiiy*y*y*y*y*fy*y*y*w*w*", &n, &K, &GP, &whh, &wx, &ws, &bias, &whead,
                        &bhead, &gaits, &stroke, &pitch, &work, &out))
    return NULL;
  Py_buffer *all[] = {&whh, &wx, &ws, &bias, &whead, &gaits, &stroke, &pitch, &work, &out};
  PyObject *ret = NULL;
  const Py_ssize_t f = sizeof(float), d = sizeof(double), HP = (K + VL - 1) / VL * VL;
  if (n < 0 || K < 1 || GP < 4 * K || GP % CB) {
    PyErr_Format(PyExc_ValueError, "n = %d, K = %d, GP = %d: need n >= 0, K >= 1, GP >= 4 K, GP %% %d == 0",
                 n, K, GP, CB);
    goto done;
  }
  if (!need(&whh, K * GP * f, "w_hh") || !need(&wx, 2 * GP * f, "w_angles") || !need(&ws, 4 * GP * f, "w_static")
      || !need(&bias, GP * f, "bias") || !need(&whead, K * f, "w_head") || !need(&gaits, 4 * n * d, "gaits")
      || !need(&stroke, 50 * n * d, "stroke") || !need(&pitch, 50 * n * d, "pitch")
      || !need(&work, ((2 * GP + 4 * HP) * n + VL) * f, "work") || !need(&out, n * d, "out"))
    goto done;
  Py_BEGIN_ALLOW_THREADS
  lstm_mean(n, K, GP, whh.buf, wx.buf, ws.buf, bias.buf, whead.buf, bhead, gaits.buf, stroke.buf, pitch.buf,
            work.buf, out.buf);
  Py_END_ALLOW_THREADS
  ret = Py_None;
  Py_INCREF(ret);
done:
  for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
  return ret;
}

static PyObject *py_motor_angles(PyObject *self, PyObject *args) {
  int n, na, nf, nph;
  double amp0, f0, step_a, step_f;
  Py_buffer gaits, s50, prow, stroke, pitch;
  if (!PyArg_ParseTuple(args, "iy*y*y*iiiddddw*w*", &n, &gaits, &s50, &prow, &na, &nf, &nph, &amp0, &f0, &step_a,
                        &step_f, &stroke, &pitch))
    return NULL;
  Py_buffer *all[] = {&gaits, &s50, &prow, &stroke, &pitch};
  PyObject *ret = NULL;
  const Py_ssize_t d = sizeof(double), rows = (Py_ssize_t)na * nf;
  if (n < 0 || na < 2 || nf < 2 || nph < 1) {
    PyErr_Format(PyExc_ValueError, "n = %d, na = %d, nf = %d, nph = %d: need n >= 0, na, nf >= 2, nph >= 1",
                 n, na, nf, nph);
    goto done;
  }
  if (!need(&gaits, 4 * n * d, "gaits") || !need(&s50, rows * 50 * d, "stroke table")
      || !need(&prow, rows * nph * d, "pitch table") || !need(&stroke, 50 * n * d, "stroke")
      || !need(&pitch, 50 * n * d, "pitch"))
    goto done;
  Py_BEGIN_ALLOW_THREADS
  motor_angles(n, gaits.buf, s50.buf, prow.buf, na, nf, nph, amp0, f0, step_a, step_f, stroke.buf, pitch.buf);
  Py_END_ALLOW_THREADS
  ret = Py_None;
  Py_INCREF(ret);
done:
  for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
  return ret;
}

/* The two kernels for other C extensions (controllers/inverse/_pattern.c calls them
 * directly, without a Python call per batch): a capsule "_C_API" holding this table.
 * _pattern.c declares the same layout; change both and the version together. */
typedef struct {
  int version;
  void (*lstm_mean)(int, int, int, const float *, const float *, const float *, const float *, const float *,
                    float, const double *, const double *, const double *, float *, double *);
  void (*motor_angles)(int, const double *, const double *, const double *, int, int, int, double, double, double,
                       double, double *, double *);
} fused_api_t;
static fused_api_t fused_api = {1, lstm_mean, motor_angles};

static PyMethodDef methods[] = {
    {"motor_angles", py_motor_angles, METH_VARARGS,
     "motor_angles(n, gaits, stroke_table, pitch_table, na, nf, nph, amp0, f0, step_a, step_f, stroke, pitch):\n"
     "the 50-sample stroke and pitch histories of MotorAngles50 into stroke, pitch (float64, (n, 50))."},
    {"lstm_mean", py_lstm_mean, METH_VARARGS,
     "lstm_mean(n, K, GP, w_hh, w_angles, w_static, bias, w_head, b_head, gaits, stroke, pitch, work, out):\n"
     "cycle-mean thrust of n gaits into out (float64, n); see finsim/surrogate/fused.py."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fused_lstm", "Fused LSTM cell kernel (one thread, float32).",
                                    -1, methods};

/* SIMD says which code the compiler made: "avx512" (the fast one), or "generic" (correct, but
 * the 64-byte vectors spill on 16-register AVX2 or SSE: 6-12x slower than the torch paths) */
PyMODINIT_FUNC PyInit__fused_lstm(void) {
  PyObject *m = PyModule_Create(&module);
#if defined(__AVX512F__)
  const char *simd = "avx512";
#else
  const char *simd = "generic";
#endif
  if (m != NULL && PyModule_AddStringConstant(m, "SIMD", simd) < 0) {
    Py_DECREF(m);
    return NULL;
  }
  PyObject *cap = m ? PyCapsule_New(&fused_api, "finsim.surrogate._fused_lstm._C_API", NULL) : NULL;
  if (m != NULL && (cap == NULL || PyModule_AddObject(m, "_C_API", cap) < 0)) {
    Py_XDECREF(cap);
    Py_DECREF(m);
    return NULL;
  }
  return m;
}
