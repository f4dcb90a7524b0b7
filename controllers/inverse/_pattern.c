/* HJPS and GPS without Python per point (optional C extension).
 *
 * Step of the data flow: thrust request -> **inverse model** (controllers/inverse/pattern.py,
 * PatternSearcher._run). The Python path spends about as long on its own bookkeeping as on
 * the forward model: each of a search's ~20 iterations makes a few dozen numpy calls on
 * 4-vectors (projection, cache keys, losses, Algorithm 2's directions). This module runs
 * the same loop, statement for statement, in C and calls back into Python only for the
 * forward model, once per batch the Python path would send (same gaits, same order).
 *
 * The arithmetic is numpy's, in its order, compiled without FP contraction or fast-math:
 *
 *   project:  g = z * steps; clip(g, lower, upper) (max then min, as numpy's clip);
 *             g0 = min(g0, s_a - s_b g2); p = s_pa - s_pb g2; g1 = clip(g1, -p, p); z = g / steps
 *   key:      rint(z * 1e9) / 1e9 + 0.0  (np.round(z, 9) + 0.0, the Objective's cache key)
 *   L_k:      sqrt(((d0 d0 + d1 d1) + d2 d2) + d3 d3), d = z - z_c  (numpy's row sum order)
 *   loss:     (w_t |target - T| + w_k L_k) + 0.0  (the Objective's sum with w_e = 0)
 *   sums:     Algorithm 2's v_j = u_a + u_b + ... in ascending-increase order (numpy's axis-0 sum)
 *
 * so every loss, every comparison and every evaluated gait equals the Python path's
 * (tests/test_inverse_pattern_kernel.py compares gaits, losses, n_evals, n_calls and the
 * cache on recorded closed-loop requests). Only for w_e = 0 (no power term).
 *
 * run(z_start, z_current, domain, target, w_t, w_k, max_evals, n_evals, n_calls, mesh,
 *     precision, mesh_divider, line_batch, search_upon_failure, speculative_poll,
 *     cache_z, cache_t, fn, gbuf, tbuf)
 *   -> (x0, x1, x2, x3, n_iterations, n_evals, n_calls, keys (bytes, n x 4 float64), thrusts (bytes))
 *
 *   domain: 16 float64: steps (4), lower (4), upper (4), stroke line (intercept, slope),
 *     pitch line (intercept, slope); cache_z / cache_t: the Objective's cache on entry
 *     (keys (n, 4), signed thrusts (n,)); fn(k): the forward model on gbuf[:k] (positive-
 *     half gaits, (cap, 4) float64), writing the k thrusts (N) into tbuf[:k] (checked in
 *     Python, through the searcher's memo) and returning the forward calls it made; returns the Objective's final cache (after forget) for the caller to keep.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define IMPROVE 1e-12
#define MAX_LINE 64
#define MAX_BATCH 96 /* gaits one evaluation hands the model (the loop needs <= 75) */

typedef struct {
  double k[4]; /* cache key (rounded normalised coordinates) */
  double t;    /* signed thrust of the command, N */
} entry;

/* The fused LSTM kernel called directly (finsim/surrogate/_fused_lstm.c exports this table
 * in its capsule "_C_API"), with the searcher's thrust memo: Objective.model_thrust's
 * statements without a Python call per batch. The table's layout is _fused_lstm.c's
 * fused_api_t, written again here (no header shared across the two packages' source
 * folders: an sdist would not carry it); its version field (1) is checked at use. */
typedef struct {
  int version;
  void (*lstm_mean)(int, int, int, const float *, const float *, const float *, const float *, const float *,
                    float, const double *, const double *, const double *, float *, double *);
  void (*motor_angles)(int, const double *, const double *, const double *, int, int, int, double, double, double,
                       double, double *, double *);
} fused_api_t;

#define N_VIEWS 7
typedef struct {
  const fused_api_t *api;
  Py_buffer views[N_VIEWS]; /* w_hh, w_angles, w_static, bias, w_head, stroke table, pitch table */
  int n_views;
  int K, GP, na, nf, nph;
  float bhead;
  double amp0, f0, step_a, step_f;
  PyObject *memo, *err, *trim; /* borrowed: the memo dict, err(n, kernel_ran), trim() */
  Py_ssize_t memo_size;
  double lo[4], hi[4]; /* the gaits the kernel takes (else err(n, 0): the model's checked call) */
} direct_t;

static void direct_release(direct_t *d) {
  for (int i = 0; i < d->n_views; i++) PyBuffer_Release(&d->views[i]);
  d->n_views = 0;
}

/* The kernel's scratch (work floats, stroke and pitch histories), kept between calls and
 * grown to the largest batch seen: a fresh one per call (~0.5 MB for 96 gaits) came from
 * mmap and paid its page faults every time. Used with the GIL held (no other thread). */
static float *scratch_work;
static double *scratch_hist;
static size_t scratch_work_n, scratch_hist_n;

static int scratch_for(const direct_t *d, Py_ssize_t n, float **work, double **stroke, double **pitch) {
  const size_t HP = (size_t)(d->K + 15) / 16 * 16;
  const size_t nw = (2 * (size_t)d->GP + 4 * HP) * (size_t)n + 16, nh = 2 * 50 * (size_t)n;
  if (nw > scratch_work_n) {
    float *p = (float *)realloc(scratch_work, sizeof(float) * nw);
    if (!p) return 0;
    scratch_work = p;
    scratch_work_n = nw;
  }
  if (nh > scratch_hist_n) {
    double *p = (double *)realloc(scratch_hist, sizeof(double) * nh);
    if (!p) return 0;
    scratch_hist = p;
    scratch_hist_n = nh;
  }
  *work = scratch_work;
  *stroke = scratch_hist;
  *pitch = scratch_hist + 50 * (size_t)n;
  return 1;
}

/* spec = (capsule, K, GP, w_hh, w_angles, w_static, bias, w_head, b_head, stroke_table, pitch_table,
 *         na, nf, nph, amp0, f0, step_a, step_f); 1 on success, 0 with an exception set */
static int direct_init(direct_t *d, PyObject *spec, PyObject *memo, PyObject *err, PyObject *trim,
                       Py_ssize_t memo_size, PyObject *bounds) {
  PyObject *capsule, *o[N_VIEWS];
  memset(d, 0, sizeof *d);
  if (!PyArg_ParseTuple(spec, "OiiOOOOOfOOiiidddd", &capsule, &d->K, &d->GP, &o[0], &o[1], &o[2], &o[3], &o[4],
                        &d->bhead, &o[5], &o[6], &d->na, &d->nf, &d->nph, &d->amp0, &d->f0, &d->step_a, &d->step_f))
    return 0;
  d->api = (const fused_api_t *)PyCapsule_GetPointer(capsule, "finsim.surrogate._fused_lstm._C_API");
  if (!d->api) return 0;
  if (d->api->version != 1 || !PyDict_Check(memo) || !PyCallable_Check(err) || !PyCallable_Check(trim)) {
    PyErr_SetString(PyExc_ValueError, "pattern kernel: bad direct-model spec");
    return 0;
  }
  for (int i = 0; i < N_VIEWS; i++) {
    if (PyObject_GetBuffer(o[i], &d->views[i], PyBUF_C_CONTIGUOUS) < 0) {
      direct_release(d);
      return 0;
    }
    d->n_views++;
  }
  {
    Py_buffer bb;
    if (PyObject_GetBuffer(bounds, &bb, PyBUF_C_CONTIGUOUS) < 0) {
      direct_release(d);
      return 0;
    }
    int ok = bb.len == 8 * (Py_ssize_t)sizeof(double);
    if (ok) {
      memcpy(d->lo, bb.buf, sizeof d->lo);
      memcpy(d->hi, (const double *)bb.buf + 4, sizeof d->hi);
    }
    PyBuffer_Release(&bb);
    /* the sizes the kernel reads (what _fused_lstm's own entry point checks) */
    const Py_ssize_t f = sizeof(float), dd = sizeof(double), rows = (Py_ssize_t)d->na * d->nf;
    const Py_ssize_t need[N_VIEWS] = {(Py_ssize_t)d->K * d->GP * f, 2 * (Py_ssize_t)d->GP * f,
                                      4 * (Py_ssize_t)d->GP * f, (Py_ssize_t)d->GP * f, (Py_ssize_t)d->K * f,
                                      rows * 50 * dd, rows * d->nph * dd};
    ok = ok && d->K >= 1 && d->GP >= 4 * d->K && d->GP % 80 == 0 && d->na >= 2 && d->nf >= 2 && d->nph >= 1;
    for (int i = 0; ok && i < N_VIEWS; i++) ok = d->views[i].len >= need[i];
    if (!ok) {
      direct_release(d);
      PyErr_SetString(PyExc_ValueError, "pattern kernel: the direct-model spec does not fit its sizes");
      return 0;
    }
  }
  d->memo = memo;
  d->err = err;
  d->trim = trim;
  d->memo_size = memo_size;
  return 1;
}

/* Thrust (N) of n positive-half gaits g (n, 4) into t: memoised ones from the memo, the rest
 * packed into gbuf and run through the kernel into tbuf (then memoised, in order). Returns the
 * forward calls made (0 or 1), or -1 with an exception set. */
static int direct_thrust(direct_t *d, const double *g, Py_ssize_t n, double *t, double *gbuf, double *tbuf) {
  PyObject *keys[MAX_BATCH];
  Py_ssize_t miss[MAX_BATCH], n_miss = 0;
  int made = -1;
  if (n > MAX_BATCH) {
    PyErr_SetString(PyExc_ValueError, "pattern kernel: batch too large");
    return -1;
  }
  for (Py_ssize_t i = 0; i < n; i++) keys[i] = NULL;
  for (Py_ssize_t i = 0; i < n; i++) {
    PyObject *key = PyBytes_FromStringAndSize((const char *)(g + 4 * i), 4 * (Py_ssize_t)sizeof(double));
    if (!key) goto out;
    PyObject *v = PyDict_GetItemWithError(d->memo, key); /* borrowed */
    if (v) {
      t[i] = PyFloat_AsDouble(v);
      Py_DECREF(key);
      if (t[i] == -1.0 && PyErr_Occurred()) goto out;
    } else if (PyErr_Occurred()) {
      Py_DECREF(key);
      goto out;
    } else {
      keys[i] = key;
      memcpy(gbuf + 4 * n_miss, g + 4 * i, sizeof(double) * 4);
      miss[n_miss++] = i;
    }
  }
  if (!n_miss) {
    made = 0;
    goto out;
  }
  {
    int takes = 1; /* every miss finite and within the bounds (NaN fails every comparison) */
    for (Py_ssize_t j = 0; j < n_miss && takes; j++)
      for (int c = 0; c < 4; c++)
        if (!(gbuf[4 * j + c] >= d->lo[c] && gbuf[4 * j + c] <= d->hi[c])) takes = 0;
    if (!takes) { /* the model's checked call on the batch fills tbuf, or raises */
      PyObject *r = PyObject_CallFunction(d->err, "ni", n_miss, 0);
      if (!r) goto out;
      Py_DECREF(r);
      goto memoise;
    }
  }
  {
    const double *s50 = (const double *)d->views[5].buf, *prow = (const double *)d->views[6].buf;
    float *work;
    double *stroke, *pitch;
    if (!scratch_for(d, n_miss, &work, &stroke, &pitch)) {
      PyErr_NoMemory();
      goto out;
    }
    d->api->motor_angles((int)n_miss, gbuf, s50, prow, d->na, d->nf, d->nph, d->amp0, d->f0, d->step_a, d->step_f,
                         stroke, pitch);
    d->api->lstm_mean((int)n_miss, d->K, d->GP, (const float *)d->views[0].buf, (const float *)d->views[1].buf,
                      (const float *)d->views[2].buf, (const float *)d->views[3].buf,
                      (const float *)d->views[4].buf, d->bhead, gbuf, stroke, pitch, work, tbuf);
  }
  for (Py_ssize_t j = 0; j < n_miss; j++) {
    if (!isfinite(tbuf[j])) { /* Objective._check_thrust's error, raised in Python */
      PyObject *r = PyObject_CallFunction(d->err, "ni", n_miss, 1);
      Py_XDECREF(r);
      if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "forward model: non-finite thrust");
      goto out;
    }
  }
memoise:
  for (Py_ssize_t j = 0; j < n_miss; j++) {
    t[miss[j]] = tbuf[j];
    PyObject *v = PyFloat_FromDouble(tbuf[j]);
    if (!v || PyDict_SetItem(d->memo, keys[miss[j]], v) < 0) {
      Py_XDECREF(v);
      goto out;
    }
    Py_DECREF(v);
  }
  if (PyDict_Size(d->memo) > d->memo_size) {
    PyObject *r = PyObject_CallNoArgs(d->trim);
    if (!r) goto out;
    Py_DECREF(r);
  }
  made = 1;
out:
  for (Py_ssize_t i = 0; i < n; i++) Py_XDECREF(keys[i]);
  return made;
}

typedef struct {
  double steps[4], lo[4], hi[4], s_a, s_b, p_a, p_b;
  double zc[4], target, w_t, w_k;
  long long max_evals, n_evals, n_calls;
  entry *cache;
  Py_ssize_t n_cache, cap_cache;
  PyObject *fn;
  double *gbuf, *tbuf;
  Py_ssize_t cap_batch;
  int line_batch;
  direct_t *direct; /* or NULL: the callback fn */
} ctx_t;

/* numpy's maximum / minimum inside clip: NaN in the first argument propagates */
static inline double np_max(double a, double b) { return isnan(a) ? a : (a > b ? a : b); }
static inline double np_min(double a, double b) { return isnan(a) ? a : (a < b ? a : b); }
static inline double np_clip(double x, double lo, double hi) { return np_min(np_max(x, lo), hi); }

static int project(const ctx_t *c, const double *z, double *out) {
  double g[4];
  for (int i = 0; i < 4; i++) g[i] = np_clip(z[i] * c->steps[i], c->lo[i], c->hi[i]);
  double ff = g[2];
  double s_max = c->s_a - c->s_b * ff;
  g[0] = (isnan(g[0]) || isnan(s_max)) ? (isnan(g[0]) ? g[0] : s_max) : (g[0] < s_max ? g[0] : s_max);
  double p_max = c->p_a - c->p_b * ff;
  g[1] = np_clip(g[1], -p_max, p_max);
  for (int i = 0; i < 4; i++) {
    if (!isfinite(g[i])) {
      PyErr_SetString(PyExc_ValueError, "pattern kernel: a projected point is not finite");
      return -1;
    }
    out[i] = g[i] / c->steps[i];
  }
  return 0;
}

static inline void key_of(const double *z, double *k) {
  for (int i = 0; i < 4; i++) k[i] = rint(z[i] * 1e9) / 1e9 + 0.0;
}

static Py_ssize_t find(const ctx_t *c, const double *k) {
  for (Py_ssize_t i = 0; i < c->n_cache; i++) {
    const double *e = c->cache[i].k;
    if (e[0] == k[0] && e[1] == k[1] && e[2] == k[2] && e[3] == k[3]) return i;
  }
  return -1;
}

static int add_entry(ctx_t *c, const double *k, double t) {
  if (c->n_cache == c->cap_cache) {
    Py_ssize_t cap = c->cap_cache ? 2 * c->cap_cache : 256;
    entry *p = (entry *)realloc(c->cache, (size_t)cap * sizeof(entry));
    if (!p) {
      PyErr_NoMemory();
      return -1;
    }
    c->cache = p;
    c->cap_cache = cap;
  }
  memcpy(c->cache[c->n_cache].k, k, sizeof(double) * 4);
  c->cache[c->n_cache].t = t;
  c->n_cache++;
  return 0;
}

static inline double kin_loss(const ctx_t *c, const double *z) {
  double d0 = z[0] - c->zc[0], d1 = z[1] - c->zc[1], d2 = z[2] - c->zc[2], d3 = z[3] - c->zc[3];
  double s = d0 * d0 + d1 * d1;
  s = s + d2 * d2;
  s = s + d3 * d3;
  return sqrt(s);
}

static inline int same(const double *a, const double *b) {
  double m = fabs(a[0] - b[0]);
  for (int i = 1; i < 4; i++) {
    double v = fabs(a[i] - b[i]);
    if (v > m) m = v;
  }
  return m <= 1e-12;
}

static inline int can_improve(const ctx_t *c, const double *z, double fx) {
  if (c->w_k == 0.0) return 1;
  return !(c->w_k * kin_loss(c, z) >= fx - IMPROVE);
}

static inline int exhausted(const ctx_t *c) { return c->n_evals >= c->max_evals; }

/* Objective.evaluate on k projected points (rows of z): one forward call for the new keys
 * (first occurrence of each, in order), then the losses from the cache. */
static int evaluate(ctx_t *c, const double *z, int k, double *f) {
  double keys[4 * MAX_BATCH];
  int new_idx[MAX_BATCH];
  if (k > MAX_BATCH) {
    PyErr_SetString(PyExc_ValueError, "pattern kernel: batch too large");
    return -1;
  }
  int n_new = 0;
  for (int i = 0; i < k; i++) {
    key_of(z + 4 * i, keys + 4 * i);
    if (find(c, keys + 4 * i) >= 0) continue;
    int seen = 0;
    for (int j = 0; j < n_new; j++) {
      const double *a = keys + 4 * new_idx[j], *b = keys + 4 * i;
      if (a[0] == b[0] && a[1] == b[1] && a[2] == b[2] && a[3] == b[3]) {
        seen = 1;
        break;
      }
    }
    if (!seen) new_idx[n_new++] = i;
  }
  if (n_new) {
    if (n_new > c->cap_batch) {
      PyErr_SetString(PyExc_ValueError, "pattern kernel: batch buffer too small");
      return -1;
    }
    double sign[MAX_BATCH], pos[4 * MAX_BATCH], tv[MAX_BATCH];
    for (int j = 0; j < n_new; j++) {
      const double *zi = z + 4 * new_idx[j];
      double *g = pos + 4 * j;
      for (int i = 0; i < 4; i++) g[i] = zi[i] * c->steps[i];
      sign[j] = g[1] < 0 ? -1.0 : 1.0;
      g[1] = fabs(g[1]);
    }
    long made;
    if (c->direct) {
      made = direct_thrust(c->direct, pos, n_new, tv, c->gbuf, c->tbuf);
      if (made < 0) return -1;
    } else {
      memcpy(c->gbuf, pos, sizeof(double) * 4 * (size_t)n_new);
      PyObject *r = PyObject_CallFunction(c->fn, "n", (Py_ssize_t)n_new);
      if (!r) return -1;
      made = PyLong_AsLong(r); /* forward calls the callback made: 0 when memoised */
      Py_DECREF(r);
      if (made == -1 && PyErr_Occurred()) return -1;
      memcpy(tv, c->tbuf, sizeof(double) * (size_t)n_new);
    }
    c->n_calls += made;
    c->n_evals += n_new;
    for (int j = 0; j < n_new; j++)
      if (add_entry(c, keys + 4 * new_idx[j], sign[j] * tv[j]) < 0) return -1;
  }
  for (int i = 0; i < k; i++) {
    Py_ssize_t e = find(c, keys + 4 * i);
    double lt = fabs(c->target - c->cache[e].t);
    double lk = kin_loss(c, z + 4 * i);
    f[i] = (c->w_t * lt + c->w_k * lk) + 0.0;
  }
  return 0;
}

/* PatternSearcher._evaluate_if_can_improve: inf where the kinematic floor rules a point out */
static int evaluate_if_can_improve(ctx_t *c, const double *z, int k, double fx, double *f) {
  int ok[MAX_BATCH], n_ok = 0;
  double sub[4 * MAX_BATCH], fs[MAX_BATCH];
  for (int i = 0; i < k; i++) {
    ok[i] = can_improve(c, z + 4 * i, fx);
    n_ok += ok[i];
  }
  if (n_ok == k) return evaluate(c, z, k, f);
  for (int i = 0; i < k; i++) f[i] = INFINITY;
  if (!n_ok) return 0;
  int j = 0;
  for (int i = 0; i < k; i++)
    if (ok[i]) memcpy(sub + 4 * j++, z + 4 * i, sizeof(double) * 4);
  if (evaluate(c, sub, n_ok, fs) < 0) return -1;
  j = 0;
  for (int i = 0; i < k; i++)
    if (ok[i]) f[i] = fs[j++];
  return 0;
}

/* pattern.walk: move from x by d (iterated projection) while the loss improves */
static int walk(ctx_t *c, double *x, double *fx, const double *d) {
  double pts[4 * MAX_LINE], f[MAX_LINE], y[4], t[4];
  int ok[MAX_LINE];
  while (!exhausted(c)) {
    int n = 0;
    memcpy(y, x, sizeof y);
    for (int s = 0; s < c->line_batch; s++) {
      for (int i = 0; i < 4; i++) t[i] = y[i] + d[i];
      if (project(c, t, y) < 0) return -1;
      if (same(y, n ? pts + 4 * (n - 1) : x)) break;
      memcpy(pts + 4 * n++, y, sizeof y);
    }
    if (!n) break;
    int all_ok = 1, first_out = n;
    for (int i = 0; i < n; i++) {
      ok[i] = can_improve(c, pts + 4 * i, *fx);
      if (!ok[i] && all_ok) {
        all_ok = 0;
        first_out = i;
      }
    }
    if (!all_ok) {
      n = first_out;
      if (!n) break;
    }
    int head = n;
    for (int i = 0; i < n; i++) {
      double k[4];
      key_of(pts + 4 * i, k);
      if (find(c, k) < 0) {
        head = i;
        break;
      }
    }
    int n_f = 0;
    if (head) {
      if (evaluate(c, pts, head, f) < 0) return -1;
      n_f = head;
    }
    if (head < n) {
      int all_improve = 1;
      for (int i = 0; i < n_f; i++)
        if (!(f[i] < *fx - IMPROVE)) {
          all_improve = 0;
          break;
        }
      if (all_improve) {
        if (evaluate(c, pts + 4 * head, n - head, f + head) < 0) return -1;
        n_f = n;
      }
    }
    int advanced = 0;
    for (int i = 0; i < n_f; i++) {
      if (f[i] < *fx - IMPROVE) {
        memcpy(x, pts + 4 * i, sizeof(double) * 4);
        *fx = f[i];
        advanced++;
      } else {
        break;
      }
    }
    if (advanced < n || n < c->line_batch || !all_ok) break;
  }
  return 0;
}

static const double DIRS[8][4] = {{1.0, 0.0, 0.0, 0.0},  {-1.0, -0.0, -0.0, -0.0}, {0.0, 1.0, 0.0, 0.0},
                                  {-0.0, -1.0, -0.0, -0.0}, {0.0, 0.0, 1.0, 0.0},  {-0.0, -0.0, -1.0, -0.0},
                                  {0.0, 0.0, 0.0, 1.0},  {-0.0, -0.0, -0.0, -1.0}};

static int poll_points(const ctx_t *c, const double *x, double m, double *poll) {
  for (int j = 0; j < 8; j++) {
    double t[4];
    for (int i = 0; i < 4; i++) t[i] = x[i] + m * DIRS[j][i];
    if (project(c, t, poll + 4 * j) < 0) return -1;
  }
  return 0;
}

/* PatternSearcher._search_upon_failure (Algorithm 2, with the speculative refined poll) */
static int search_upon_failure(ctx_t *c, double *x, double *fx, const double *poll, const double *fp,
                               int has_next, double m_next, int speculative, int *moved) {
  double u[4][4], inc[4];
  for (int k = 0; k < 4; k++) {
    int a = 2 * k, b = 2 * k + 1;
    int null_a = same(poll + 4 * a, x), null_b = same(poll + 4 * b, x);
    if (null_a && null_b) {
      for (int i = 0; i < 4; i++) u[k][i] = 0.0;
      inc[k] = INFINITY;
      continue;
    }
    int best = null_a ? b : null_b ? a : (fp[a] <= fp[b] ? a : b);
    for (int i = 0; i < 4; i++) u[k][i] = poll[4 * best + i] - x[i];
    inc[k] = fp[best] - *fx;
  }
  int order[4] = {0, 1, 2, 3};
  for (int i = 1; i < 4; i++) { /* stable insertion sort, ascending */
    int o = order[i], j = i - 1;
    while (j >= 0 && inc[order[j]] > inc[o]) {
      order[j + 1] = order[j];
      j--;
    }
    order[j + 1] = o;
  }
  double vs[3][4], first[3 * 4], f_first[3];
  for (int r = 0; r < 3; r++) {
    int count = 4 - r; /* j + 1 for j = 3, 2, 1 */
    double t[4];
    for (int i = 0; i < 4; i++) vs[r][i] = u[order[0]][i];
    for (int q = 1; q < count; q++)
      for (int i = 0; i < 4; i++) vs[r][i] = vs[r][i] + u[order[q]][i];
    for (int i = 0; i < 4; i++) t[i] = x[i] + vs[r][i];
    if (project(c, t, first + 4 * r) < 0) return -1;
  }
  double spec_keys[8 * 4];
  int n_spec = 0;
  if (speculative && has_next && c->n_evals + 3 + 8 < c->max_evals) {
    double spec[8 * 4], batch[11 * 4], fb[11], taken[11 * 4];
    int n_taken = 0, n_batch = 0;
    if (poll_points(c, x, m_next, spec) < 0) return -1;
    for (int r = 0; r < 3; r++) {
      if (!can_improve(c, first + 4 * r, *fx)) continue;
      memcpy(batch + 4 * n_batch++, first + 4 * r, sizeof(double) * 4);
      key_of(first + 4 * r, taken + 4 * n_taken++);
    }
    int n_first_ok = n_batch;
    for (int j = 0; j < 8; j++) {
      double k[4];
      key_of(spec + 4 * j, k);
      int dup = 0;
      for (int q = 0; q < n_taken; q++) {
        const double *e = taken + 4 * q;
        if (e[0] == k[0] && e[1] == k[1] && e[2] == k[2] && e[3] == k[3]) {
          dup = 1;
          break;
        }
      }
      if (dup || find(c, k) >= 0) continue;
      memcpy(taken + 4 * n_taken++, k, sizeof k);
      memcpy(spec_keys + 4 * n_spec++, k, sizeof k);
      memcpy(batch + 4 * n_batch++, spec + 4 * j, sizeof(double) * 4);
    }
    if (n_batch > n_first_ok && evaluate(c, batch, n_batch, fb) < 0) return -1;
  }
  if (evaluate_if_can_improve(c, first, 3, *fx, f_first) < 0) return -1;
  for (int r = 0; r < 3; r++) {
    if (f_first[r] < *fx - IMPROVE) {
      for (int s = 0; s < n_spec; s++) { /* Objective.forget: as if never asked */
        Py_ssize_t e = find(c, spec_keys + 4 * s);
        if (e >= 0) {
          c->cache[e] = c->cache[c->n_cache - 1];
          c->n_cache--;
          c->n_evals -= 1;
        }
      }
      memcpy(x, first + 4 * r, sizeof(double) * 4);
      *fx = f_first[r];
      if (walk(c, x, fx, vs[r]) < 0) return -1;
      *moved = 1;
      return 0;
    }
  }
  *moved = 0;
  return 0;
}

static PyObject *run(PyObject *self, PyObject *args) {
  Py_buffer zsb, zcb, db, czb, ctb, gb, tb;
  double target, w_t, w_k, mesh, precision, divider;
  long long max_evals, n_evals, n_calls;
  int line_batch, sufail, speculative;
  PyObject *fn, *spec = Py_None, *memo = Py_None, *err = Py_None, *trim = Py_None, *bounds = Py_None;
  Py_ssize_t memo_size = 0;
  if (!PyArg_ParseTuple(args, "y*y*y*dddLLLdddiiiy*y*Ow*w*|OOOOnO", &zsb, &zcb, &db, &target, &w_t, &w_k,
                        &max_evals, &n_evals, &n_calls, &mesh, &precision, &divider, &line_batch,
                        &sufail, &speculative, &czb, &ctb, &fn, &gb, &tb, &spec, &memo, &err, &trim, &memo_size,
                        &bounds))
    return NULL;
  PyObject *ret = NULL;
  ctx_t c;
  direct_t direct;
  memset(&c, 0, sizeof c);
  memset(&direct, 0, sizeof direct);
  if (spec != Py_None) {
    if (!direct_init(&direct, spec, memo, err, trim, memo_size, bounds)) goto done;
    c.direct = &direct;
  }
  Py_ssize_t n0 = ctb.len / (Py_ssize_t)sizeof(double);
  if (zsb.len != 4 * (Py_ssize_t)sizeof(double) || zcb.len != 4 * (Py_ssize_t)sizeof(double) ||
      db.len != 16 * (Py_ssize_t)sizeof(double) || czb.len != 4 * n0 * (Py_ssize_t)sizeof(double) ||
      line_batch < 1 || line_batch > MAX_LINE || !PyCallable_Check(fn) ||
      gb.len < 4 * 16 * (Py_ssize_t)sizeof(double) || tb.len * 4 != gb.len) {
    PyErr_SetString(PyExc_ValueError, "pattern kernel: bad arguments");
    goto done;
  }
  {
    const double *dom = (const double *)db.buf;
    memcpy(c.steps, dom, sizeof c.steps);
    memcpy(c.lo, dom + 4, sizeof c.lo);
    memcpy(c.hi, dom + 8, sizeof c.hi);
    c.s_a = dom[12];
    c.s_b = dom[13];
    c.p_a = dom[14];
    c.p_b = dom[15];
    memcpy(c.zc, zcb.buf, sizeof c.zc);
    c.target = target;
    c.w_t = w_t;
    c.w_k = w_k;
    c.max_evals = max_evals;
    c.n_evals = n_evals;
    c.n_calls = n_calls;
    c.fn = fn;
    c.gbuf = (double *)gb.buf;
    c.tbuf = (double *)tb.buf;
    c.cap_batch = tb.len / (Py_ssize_t)sizeof(double);
    if (c.cap_batch > MAX_BATCH) c.cap_batch = MAX_BATCH;
    c.line_batch = line_batch;
    const double *cz = (const double *)czb.buf, *ct = (const double *)ctb.buf;
    for (Py_ssize_t i = 0; i < n0; i++)
      if (add_entry(&c, cz + 4 * i, ct[i]) < 0) goto done;

    double x[4], fx = 0.0, poll[8 * 4], fp[8], f9[9], b9[9 * 4];
    int have_fx = 0;
    memcpy(x, zsb.buf, sizeof x);
    double m = mesh;
    long n_iter = 0;
    const double floor_m = precision * (1.0 - 1e-9);
    while (m >= floor_m && !exhausted(&c)) {
      n_iter++;
      if (poll_points(&c, x, m, poll) < 0) goto done;
      if (!have_fx) {
        memcpy(b9, x, sizeof x);
        memcpy(b9 + 4, poll, sizeof poll);
        if (evaluate(&c, b9, 9, f9) < 0) goto done;
        fx = f9[0];
        memcpy(fp, f9 + 1, sizeof fp);
        have_fx = 1;
      } else if (sufail) {
        if (evaluate(&c, poll, 8, fp) < 0) goto done;
      } else {
        if (evaluate_if_can_improve(&c, poll, 8, fx, fp) < 0) goto done;
      }
      int j = 0;
      for (int i = 1; i < 8; i++)
        if (fp[i] < fp[j]) j = i;
      if (fp[j] < fx - IMPROVE) {
        double d[4];
        for (int i = 0; i < 4; i++) d[i] = poll[4 * j + i] - x[i];
        memcpy(x, poll + 4 * j, sizeof x);
        fx = fp[j];
        if (walk(&c, x, &fx, d) < 0) goto done;
        continue;
      }
      if (sufail && !exhausted(&c)) {
        double m_next = m / divider;
        int nxt = m_next >= floor_m, moved = 0;
        if (search_upon_failure(&c, x, &fx, poll, fp, nxt, m_next, speculative, &moved) < 0) goto done;
        if (moved) continue;
      }
      m /= divider;
    }
    PyObject *keys = PyBytes_FromStringAndSize(NULL, c.n_cache * 4 * (Py_ssize_t)sizeof(double));
    PyObject *thr = PyBytes_FromStringAndSize(NULL, c.n_cache * (Py_ssize_t)sizeof(double));
    if (!keys || !thr) {
      Py_XDECREF(keys);
      Py_XDECREF(thr);
      goto done;
    }
    double *kp = (double *)PyBytes_AS_STRING(keys), *tp = (double *)PyBytes_AS_STRING(thr);
    for (Py_ssize_t i = 0; i < c.n_cache; i++) {
      memcpy(kp + 4 * i, c.cache[i].k, sizeof(double) * 4);
      tp[i] = c.cache[i].t;
    }
    ret = Py_BuildValue("(ddddlLLNN)", x[0], x[1], x[2], x[3], n_iter, c.n_evals, c.n_calls, keys, thr);
  }
done:
  free(c.cache);
  if (c.direct) direct_release(c.direct);
  PyBuffer_Release(&zsb);
  PyBuffer_Release(&zcb);
  PyBuffer_Release(&db);
  PyBuffer_Release(&czb);
  PyBuffer_Release(&ctb);
  PyBuffer_Release(&gb);
  PyBuffer_Release(&tb);
  return ret;
}

/* Objective.terms for w_e = 0 (controllers/inverse/loss.py): the cache keys, the cache
 * lookups, the new points' positive-half gaits and their signs, one fill(n) callback for
 * the new points (Objective.model_thrust: memo, forward call, checks), the cache entries
 * (key tuple -> (signed thrust, nan)) and the losses, in the Python statements' order.
 *
 * terms(z (k, 4), cache dict, z_current (4), steps (4), target, w_t, w_k, fill, gbuf, tbuf,
 *       loss, thrust, lt, lk[, spec, memo, err, trim, memo_size])
 *   -> (new points (the caller adds them to n_evals), forward calls made by the direct model)
 * With spec (the fused kernel and the memo, see direct_init) the new points' thrusts come from
 * direct_thrust; without, from fill(n), which counts its own calls (0 returned here). */
static PyObject *terms(PyObject *self, PyObject *args) {
  Py_buffer zb, zcb, sb, gb, tb, lb, thb, ltb, lkb;
  PyObject *cache, *fill, *spec = Py_None, *memo = Py_None, *err = Py_None, *trim = Py_None, *bounds = Py_None;
  Py_ssize_t memo_size = 0;
  double target, w_t, w_k;
  if (!PyArg_ParseTuple(args, "y*O!y*y*dddOw*w*w*w*w*w*|OOOOnO", &zb, &PyDict_Type, &cache, &zcb, &sb, &target,
                        &w_t, &w_k, &fill, &gb, &tb, &lb, &thb, &ltb, &lkb, &spec, &memo, &err, &trim, &memo_size,
                        &bounds))
    return NULL;
  PyObject *ret = NULL, **keys = NULL;
  direct_t direct;
  int have_direct = 0;
  double *pos = NULL, *tv = NULL;
  Py_ssize_t k = zb.len / (Py_ssize_t)(4 * sizeof(double)), n_keys = 0;
  Py_ssize_t cap = tb.len / (Py_ssize_t)sizeof(double);
  if (zb.len != k * 4 * (Py_ssize_t)sizeof(double) || zcb.len != 4 * (Py_ssize_t)sizeof(double) ||
      sb.len != 4 * (Py_ssize_t)sizeof(double) || gb.len != 4 * tb.len || k > cap ||
      lb.len < k * (Py_ssize_t)sizeof(double) || thb.len < k * (Py_ssize_t)sizeof(double) ||
      ltb.len < k * (Py_ssize_t)sizeof(double) || lkb.len < k * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "terms: bad buffer sizes");
    goto done;
  }
  {
    const double *z = (const double *)zb.buf, *zc = (const double *)zcb.buf, *st = (const double *)sb.buf;
    double *g = (double *)gb.buf, *t = (double *)tb.buf;
    double *loss = (double *)lb.buf, *thr = (double *)thb.buf, *lt = (double *)ltb.buf, *lk = (double *)lkb.buf;
    keys = (PyObject **)calloc((size_t)(k ? k : 1), sizeof(PyObject *));
    Py_ssize_t *new_idx = (Py_ssize_t *)malloc(sizeof(Py_ssize_t) * (size_t)(k ? k : 1));
    double *sign = (double *)malloc(sizeof(double) * (size_t)(k ? k : 1));
    pos = (double *)malloc(sizeof(double) * 4 * (size_t)(k ? k : 1));
    tv = (double *)malloc(sizeof(double) * (size_t)(k ? k : 1));
    if (spec != Py_None && k <= MAX_BATCH) {
      if (!direct_init(&direct, spec, memo, err, trim, memo_size, bounds)) {
        free(new_idx);
        free(sign);
        goto done;
      }
      have_direct = 1;
    }
    if (!keys || !new_idx || !sign || !pos || !tv) {
      free(new_idx);
      free(sign);
      PyErr_NoMemory();
      goto done;
    }
    Py_ssize_t n_new = 0;
    int failed = 0;
    for (Py_ssize_t i = 0; i < k && !failed; i++) {
      double kv[4];
      key_of(z + 4 * i, kv);
      PyObject *key = Py_BuildValue("(dddd)", kv[0], kv[1], kv[2], kv[3]);
      if (!key) {
        failed = 1;
        break;
      }
      keys[n_keys++] = key;
      int in_cache = PyDict_Contains(cache, key);
      if (in_cache < 0) {
        failed = 1;
        break;
      }
      if (in_cache) continue;
      int seen = 0;
      for (Py_ssize_t j = 0; j < n_new; j++) {
        int eq = PyObject_RichCompareBool(keys[new_idx[j]], key, Py_EQ);
        if (eq < 0) {
          failed = 1;
          break;
        }
        if (eq) {
          seen = 1;
          break;
        }
      }
      if (failed || seen) continue;
      double *row = pos + 4 * n_new;
      for (int c = 0; c < 4; c++) row[c] = z[4 * i + c] * st[c];
      sign[n_new] = row[1] < 0 ? -1.0 : 1.0;
      row[1] = fabs(row[1]);
      new_idx[n_new++] = i;
    }
    long made = 0;
    if (!failed && n_new) {
      if (have_direct) {
        made = direct_thrust(&direct, pos, n_new, tv, g, t);
        if (made < 0) failed = 1;
      } else {
        memcpy(g, pos, sizeof(double) * 4 * (size_t)n_new);
        PyObject *r = PyObject_CallFunction(fill, "n", n_new); /* counts its own calls */
        if (!r) failed = 1;
        Py_XDECREF(r);
        if (!failed) memcpy(tv, t, sizeof(double) * (size_t)n_new);
      }
      for (Py_ssize_t j = 0; j < n_new && !failed; j++) {
        PyObject *v = Py_BuildValue("(dd)", sign[j] * tv[j], Py_NAN);
        if (!v || PyDict_SetItem(cache, keys[new_idx[j]], v) < 0) failed = 1;
        Py_XDECREF(v);
      }
    }
    for (Py_ssize_t i = 0; i < k && !failed; i++) {
      PyObject *v = PyDict_GetItemWithError(cache, keys[i]); /* borrowed */
      if (!v || !PyTuple_Check(v) || PyTuple_GET_SIZE(v) < 1) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_KeyError, "terms: a cache entry is missing");
        failed = 1;
        break;
      }
      double ti = PyFloat_AsDouble(PyTuple_GET_ITEM(v, 0));
      if (ti == -1.0 && PyErr_Occurred()) {
        failed = 1;
        break;
      }
      thr[i] = ti;
      lt[i] = fabs(target - ti);
      double d0 = z[4 * i] - zc[0], d1 = z[4 * i + 1] - zc[1], d2 = z[4 * i + 2] - zc[2], d3 = z[4 * i + 3] - zc[3];
      double sq = d0 * d0 + d1 * d1;
      sq = sq + d2 * d2;
      sq = sq + d3 * d3;
      lk[i] = sqrt(sq);
      loss[i] = w_t * lt[i] + w_k * lk[i];
    }
    free(new_idx);
    free(sign);
    if (!failed) ret = Py_BuildValue("(nl)", n_new, made);
  }
done:
  if (have_direct) direct_release(&direct);
  free(pos);
  free(tv);
  if (keys) {
    for (Py_ssize_t i = 0; i < n_keys; i++) Py_DECREF(keys[i]);
    free(keys);
  }
  PyBuffer_Release(&zb);
  PyBuffer_Release(&zcb);
  PyBuffer_Release(&sb);
  PyBuffer_Release(&gb);
  PyBuffer_Release(&tb);
  PyBuffer_Release(&lb);
  PyBuffer_Release(&thb);
  PyBuffer_Release(&ltb);
  PyBuffer_Release(&lkb);
  return ret;
}

static PyMethodDef methods[] = {
    {"run", run, METH_VARARGS, "HJPS / GPS on the Objective's arithmetic (see the module comment)."},
    {"terms", terms, METH_VARARGS, "Objective.terms for w_e = 0 (see the function's comment)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_pattern",
                                    "HJPS and GPS loop in C (controllers/inverse/_pattern.c).", -1, methods};

/* The direct model call for the map searcher's compiled run (controllers/inverse/_map_starts.c,
 * run): a capsule "_DIRECT_API" holding this table. The handle is opaque to the caller, which
 * allocates `size` bytes for it; init takes the spec tuple and the memo arguments of terms()
 * (1, or 0 with an exception set), thrust is direct_thrust (forward calls made, -1 with an
 * exception set), release drops the buffer views. Layout written again in _map_starts.c
 * (direct_api_t); version 1. */
typedef struct {
  int version;
  size_t size;
  int (*init)(void *, PyObject *, PyObject *, PyObject *, PyObject *, Py_ssize_t, PyObject *);
  int (*thrust)(void *, const double *, Py_ssize_t, double *, double *, double *);
  void (*release)(void *);
} direct_api_t;

static int api_init(void *h, PyObject *spec, PyObject *memo, PyObject *err, PyObject *trim, Py_ssize_t memo_size,
                    PyObject *bounds) {
  return direct_init((direct_t *)h, spec, memo, err, trim, memo_size, bounds);
}
static int api_thrust(void *h, const double *g, Py_ssize_t n, double *t, double *gbuf, double *tbuf) {
  return direct_thrust((direct_t *)h, g, n, t, gbuf, tbuf);
}
static void api_release(void *h) { direct_release((direct_t *)h); }
static direct_api_t direct_api = {1, sizeof(direct_t), api_init, api_thrust, api_release};

PyMODINIT_FUNC PyInit__pattern(void) {
  PyObject *m = PyModule_Create(&module);
  PyObject *cap = m ? PyCapsule_New(&direct_api, "finsim.controllers.inverse._pattern._DIRECT_API", NULL) : NULL;
  if (!cap || PyModule_AddObject(m, "_DIRECT_API", cap) < 0) {
    Py_XDECREF(cap);
    Py_XDECREF(m);
    return NULL;
  }
  return m;
}
