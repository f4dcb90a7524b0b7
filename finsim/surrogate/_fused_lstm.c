/* Fused LSTM cell kernel for finsim's mean-thrust path (finsim/surrogate/fused.py).
 *
 * One thread, float32, no allocation: the caller owns every buffer. Per step and per
 * block of R <= 4 gaits x 16 hidden units, the gate pre-activations of the four gates
 * (64 columns) stay in registers through the whole K = 100 recurrent product; the gate
 * nonlinearities, the cell update, the new hidden state and its running sum are then
 * computed on those registers (no gates buffer). The input projection is folded into
 * the accumulator's start value: base[b] = bias + static[b] @ W_static (once per call,
 * the static kinematics are constant over the cycle) plus stroke_t W_stroke + pitch_t
 * W_pitch. After the 50 steps the head is applied to the mean hidden state.
 *
 * Column layout (set up by fused.py): G = 4 * HP columns, HP = hidden padded to a
 * multiple of 16; column block q (64 wide) is [i | f | o | g] for units 16q .. 16q+15.
 * Padded units have zero weights and bias, so their c and h stay exactly 0.
 *
 * tanh is the rational approximation of Eigen (generic_fast_tanh_float, max abs error
 * 3.4e-7 against float64 tanh; Eigen's tiny-|x| branch dropped: its relative error there
 * is 1.3e-7), the reciprocal by rcp14 plus a Newton step where AVX-512 is there;
 * sigmoid(x) = 0.5 tanh(x / 2) + 0.5.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#define VL 16
typedef float v16 __attribute__((vector_size(64)));
typedef float v16u __attribute__((vector_size(64), aligned(4)));  /* unaligned loads/stores */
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

static inline v16 vsigmoid(v16 x) { return splat(0.5f) * vtanh(splat(0.5f) * x) + splat(0.5f); }

/* The gate nonlinearities and the cell update of one gait's 16 units, on registers. */
static inline __attribute__((always_inline)) void cell(v16 ai, v16 af, v16 ao, v16 ag, float *c, float *hnext,
                                                       float *hsum) {
  const v16 cn = vsigmoid(af) * ld(c) + vsigmoid(ai) * vtanh(ag);
  st(c, cn);
  const v16 hn = vsigmoid(ao) * vtanh(cn);
  st(hnext, hn);
  st(hsum, ld(hsum) + hn);
}

/* Accumulator start value of gait b, columns col .. col + 63: base + stroke_t w_s + pitch_t w_p. */
#define INIT(r, b)                                                                             \
  const float s##r = (float)stroke[(b) * 50 + t], p##r = (float)pitch[(b) * 50 + t];           \
  const float *bs##r = base + (size_t)(b) * G + col;                                           \
  v16 a##r##0 = ld(bs##r) + splat(s##r) * ld(wx + col) + splat(p##r) * ld(wx + G + col);       \
  v16 a##r##1 = ld(bs##r + 16) + splat(s##r) * ld(wx + col + 16) + splat(p##r) * ld(wx + G + col + 16); \
  v16 a##r##2 = ld(bs##r + 32) + splat(s##r) * ld(wx + col + 32) + splat(p##r) * ld(wx + G + col + 32); \
  v16 a##r##3 = ld(bs##r + 48) + splat(s##r) * ld(wx + col + 48) + splat(p##r) * ld(wx + G + col + 48); \
  const float *hp##r = hprev + (size_t)(b) * HP

#define FMA4(r)                                 \
  do {                                          \
    const v16 hk = splat(hp##r[k]);             \
    a##r##0 += hk * w0;                         \
    a##r##1 += hk * w1;                         \
    a##r##2 += hk * w2;                         \
    a##r##3 += hk * w3;                         \
  } while (0)

#define CELL(r, b)                                                                                   \
  cell(a##r##0, a##r##1, a##r##2, a##r##3, c + (size_t)(b) * HP + 16 * q, hnext + (size_t)(b) * HP + 16 * q, \
       hsum + (size_t)(b) * HP + 16 * q)

/* One step of unit block q for gaits b .. b+3 (four gaits share every weight load). */
static void step4(int q, int b, int t, int K, int HP, const float *whh, const float *wx, const float *base,
                  const double *stroke, const double *pitch, const float *hprev, float *hnext, float *c,
                  float *hsum) {
  const int G = 4 * HP;
  {
    const int col = 64 * q;
    INIT(0, b);
    INIT(1, b + 1);
    INIT(2, b + 2);
    INIT(3, b + 3);
    for (int k = 0; k < K; k++) {
      const float *w = whh + (size_t)k * G + col;
      const v16 w0 = ld(w), w1 = ld(w + 16), w2 = ld(w + 32), w3 = ld(w + 48);
      FMA4(0);
      FMA4(1);
      FMA4(2);
      FMA4(3);
    }
    CELL(0, b);
    CELL(1, b + 1);
    CELL(2, b + 2);
    CELL(3, b + 3);
  }
}

/* One step of unit block q for gait b alone (the batch remainder, and batch 1). */
static void step1(int q, int b, int t, int K, int HP, const float *whh, const float *wx, const float *base,
                  const double *stroke, const double *pitch, const float *hprev, float *hnext, float *c,
                  float *hsum) {
  const int G = 4 * HP;
  {
    const int col = 64 * q;
    INIT(0, b);
    for (int k = 0; k < K; k++) {
      const float *w = whh + (size_t)k * G + col;
      const v16 w0 = ld(w), w1 = ld(w + 16), w2 = ld(w + 32), w3 = ld(w + 48);
      FMA4(0);
    }
    CELL(0, b);
  }
}

/* The whole cycle for n gaits: out[b] = b_head + w_head . mean_t h_t[b]. */
static void lstm_mean(int n, int K, int HP, const float *whh, const float *wx, const float *ws,
                      const float *bias, const float *whead, float bhead, const double *gaits,
                      const double *stroke, const double *pitch, float *work, double *out) {
  const int G = 4 * HP;
  float *base = work, *h0 = base + (size_t)n * G, *h1 = h0 + (size_t)n * HP;
  float *c = h1 + (size_t)n * HP, *hsum = c + (size_t)n * HP;
  for (int b = 0; b < n; b++) {
    float *row = base + (size_t)b * G;
    const float g0 = (float)gaits[4 * b], g1 = (float)gaits[4 * b + 1];
    const float g2 = (float)gaits[4 * b + 2], g3 = (float)gaits[4 * b + 3];
    for (int j = 0; j < G; j++)
      row[j] = bias[j] + g0 * ws[j] + g1 * ws[G + j] + g2 * ws[2 * G + j] + g3 * ws[3 * G + j];
  }
  memset(h0, 0, sizeof(float) * (size_t)n * HP * 4);  /* h0, h1, c, hsum */
  for (int t = 0; t < 50; t++) {
    const float *hprev = (t & 1) ? h1 : h0;
    float *hnext = (t & 1) ? h0 : h1;
    /* unit block outermost: its 64 weight columns (K x 64 floats, 25.6 kB for K = 100) stay in
       L1 while every gait uses them, instead of streaming all of W_hh from L2 per 4 gaits */
    for (int q = 0; q < HP / VL; q++) {
      int b = 0;
      for (; b + 4 <= n; b += 4) step4(q, b, t, K, HP, whh, wx, base, stroke, pitch, hprev, hnext, c, hsum);
      for (; b < n; b++) step1(q, b, t, K, HP, whh, wx, base, stroke, pitch, hprev, hnext, c, hsum);
    }
  }
  for (int b = 0; b < n; b++) {
    float acc = 0.0f;
    for (int u = 0; u < HP; u++) acc += whead[u] * hsum[(size_t)b * HP + u];
    out[b] = (double)(acc / 50.0f + bhead);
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
  int n, K, HP;
  float bhead;
  Py_buffer whh, wx, ws, bias, whead, gaits, stroke, pitch, work, out;
  if (!PyArg_ParseTuple(args, "iiiy*y*y*y*y*fy*y*y*w*w*", &n, &K, &HP, &whh, &wx, &ws, &bias, &whead,
                        &bhead, &gaits, &stroke, &pitch, &work, &out))
    return NULL;
  Py_buffer *all[] = {&whh, &wx, &ws, &bias, &whead, &gaits, &stroke, &pitch, &work, &out};
  PyObject *ret = NULL;
  const Py_ssize_t G = 4 * (Py_ssize_t)HP, f = sizeof(float), d = sizeof(double);
  if (n < 0 || K < 1 || HP < K || HP % VL) {
    PyErr_Format(PyExc_ValueError, "n = %d, K = %d, HP = %d: need n >= 0, 1 <= K <= HP, HP %% 16 == 0", n, K, HP);
    goto done;
  }
  if (!need(&whh, K * G * f, "w_hh") || !need(&wx, 2 * G * f, "w_angles") || !need(&ws, 4 * G * f, "w_static")
      || !need(&bias, G * f, "bias") || !need(&whead, HP * f, "w_head") || !need(&gaits, 4 * n * d, "gaits")
      || !need(&stroke, 50 * n * d, "stroke") || !need(&pitch, 50 * n * d, "pitch")
      || !need(&work, (G + 4 * HP) * n * f, "work") || !need(&out, n * d, "out"))
    goto done;
  Py_BEGIN_ALLOW_THREADS
  lstm_mean(n, K, HP, whh.buf, wx.buf, ws.buf, bias.buf, whead.buf, bhead, gaits.buf, stroke.buf, pitch.buf,
            work.buf, out.buf);
  Py_END_ALLOW_THREADS
  ret = Py_None;
  Py_INCREF(ret);
done:
  for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) PyBuffer_Release(all[i]);
  return ret;
}

static PyMethodDef methods[] = {
    {"lstm_mean", py_lstm_mean, METH_VARARGS,
     "lstm_mean(n, K, HP, w_hh, w_angles, w_static, bias, w_head, b_head, gaits, stroke, pitch, work, out):\n"
     "cycle-mean thrust of n gaits into out (float64, n); see finsim/surrogate/fused.py."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fused_lstm", "Fused LSTM cell kernel (one thread, float32).",
                                    -1, methods};

PyMODINIT_FUNC PyInit__fused_lstm(void) { return PyModule_Create(&module); }
