/* The map searcher's compiled kernels (optional C extension).
 *
 * Step of the data flow: thrust request -> **inverse model** (controllers/inverse/thrust_map.py,
 * ThrustMapSearcher). The numpy path makes about 15 passes over the map's m points (~20 000)
 * per request for the warm starts, each through memory, and some 30 small numpy calls per
 * refinement step; these kernels do the same with the same formulas in float64 (compiled
 * without fast-math or FP contraction).
 *
 * choose: the warm starts. With
 *
 *   L_t[i] = |target - T[i]|
 *   L_k[i] = sqrt(max((|z_i|^2 - 2 (z_i . z_c)) + |z_c|^2, 0))
 *   z_i . z_c = (z0 c0 + z2 c2) + (z1 c1 + z3 c3)
 *   a[i]   = w_t L_t[i] + w_k L_k[i]
 *
 * the n_top smallest a[i] in ascending order (ties: lower index first) and the greedy
 * choice of up to n_starts of them at least sqrt(min_sep2) apart (squared distance
 * ((d0^2 + d1^2) + d2^2) + d3^2); and the points with L_t <= tol (ascending index) with
 * their L_k, from which the caller picks the nearest with numpy's own argpartition (on
 * the grid, points at equal distance from the current gait are common, and numpy breaks
 * such ties its own way). A tie among the n_top + 1 smallest a[i] is reported, and the
 * caller then takes the numpy path (numpy's argpartition orders ties its own way too).
 * The map comes sorted by thrust, so the points are visited in ascending L_t from the
 * target's place and the visit stops where w_t L_t alone exceeds the ranked losses: the
 * result is that of a pass over all points, for a fraction of the reads.
 *
 * The dot product's order is the one OpenBLAS's matrix-vector kernel gives numpy's
 * ``z @ z_c`` for 4 columns (the two halves of a 4-vector added pairwise; equal bits on
 * every row, checked on the map), and |z_c|^2 comes from numpy, so L_k has the numpy
 * path's bits and the ranking is the same. That matters: on the grid, points at equal
 * distance from the current gait are common, and their order is decided by the last bit.
 * Another BLAS may round z @ z_c otherwise; then the two paths can order such ties
 * differently (the chosen points are the map's own values either way).
 *
 * choose(T, Z, zsq, orig, target, zc0..zc3, czc, w_t, w_k, n_top, n_starts, min_sep2, tol,
 *        out, near_idx, near_lk) -> (n_out, n_near, tie)
 *   T (m,) ascending, zsq (m,) and Z (m, 4) in the same order, float64 C-contiguous; orig
 *   int64 (m,): each point's map index; out int64 (>= n_starts): map indices; near_idx
 *   int64 (2 m,) scratch, on return its first n_near entries the map indices of the points
 *   with L_t <= tol, ascending, near_lk float64 (m,) their L_k.
 * Compiled with -fno-math-errno so that sqrt vectorises (no effect on its values).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#define MAX_TOP 256

/* (value, index) pairs ordered lexicographically: the ranked losses' order (ties: the
 * lower index first). The ranked list is a max-heap of the cap smallest pairs seen. */
static inline int pair_gt(double va, int64_t ia, double vb, int64_t ib) {
  return va > vb || (va == vb && ia > ib);
}

static int cmp_pair_index(const void *a, const void *b) {
  int64_t ia = *(const int64_t *)a, ib = *(const int64_t *)b;
  return (ia > ib) - (ia < ib);
}

static PyObject *choose(PyObject *self, PyObject *args) {
  Py_buffer tb, zb, sb, xb, ob, nib, nlb;
  double target, c0, c1, c2, c3, czc, w_t, w_k, min_sep2, tol;
  int n_top, n_starts;
  if (!PyArg_ParseTuple(args, "y*y*y*y*ddddddddiiddw*w*w*", &tb, &zb, &sb, &xb, &target, &c0, &c1, &c2,
                        &c3, &czc, &w_t, &w_k, &n_top, &n_starts, &min_sep2, &tol, &ob, &nib, &nlb))
    return NULL;
  PyObject *ret = NULL;
  Py_ssize_t m = tb.len / (Py_ssize_t)sizeof(double);
  if (zb.len < m * 4 * (Py_ssize_t)sizeof(double) || sb.len < m * (Py_ssize_t)sizeof(double) ||
      xb.len < m * (Py_ssize_t)sizeof(int64_t) || n_top < 0 || n_top >= MAX_TOP || n_starts < 0 ||
      ob.len < (Py_ssize_t)n_starts * (Py_ssize_t)sizeof(int64_t) ||
      nib.len < 2 * m * (Py_ssize_t)sizeof(int64_t) || nlb.len < m * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "choose: bad buffer sizes or counts");
    goto done;
  }
  {
    /* T ascending (the map sorted by thrust), Z and zsq in that order, orig[j] the map
     * index of sorted point j. */
    const double *T = (const double *)tb.buf, *Z = (const double *)zb.buf, *zsq = (const double *)sb.buf;
    const int64_t *orig = (const int64_t *)xb.buf;
    int64_t *out = (int64_t *)ob.buf, *near_pairs = (int64_t *)nib.buf;  /* (orig index, sorted pos) */
    double *near_lk = (double *)nlb.buf;
    double top_v[MAX_TOP];
    int64_t top_i[MAX_TOP], top_j[MAX_TOP];
    int n_t = 0;
    Py_ssize_t n_near = 0;
    if (n_top > m) n_top = (int)m;
    int cap = n_top < m ? n_top + 1 : n_top;  /* one more: a tie at the boundary is seen */
    /* Visit the points in ascending L_t, outwards from the target's place in T: a = w_t L_t
     * + w_k L_k >= w_t L_t (a non-negative addend never rounds below), so once the next
     * point's w_t L_t exceeds the heap's largest loss and its L_t exceeds tol, no later
     * point can enter either list. */
    Py_ssize_t lo = 0, hi = m;
    while (lo < hi) {
      Py_ssize_t mid = lo + (hi - lo) / 2;
      if (T[mid] < target) lo = mid + 1; else hi = mid;
    }
    Py_ssize_t left = lo - 1, right = lo;
    while (left >= 0 || right < m) {
      Py_ssize_t j;
      double lt_l = left >= 0 ? fabs(target - T[left]) : INFINITY;
      double lt_r = right < m ? fabs(target - T[right]) : INFINITY;
      if (lt_l <= lt_r) j = left--; else j = right++;
      double lt = lt_l <= lt_r ? lt_l : lt_r;
      double wl = w_t * lt;
      if (lt > tol && (cap == 0 || (n_t == cap && wl > top_v[0]))) break;
      const double *z = Z + 4 * j;
      double dot = (z[0] * c0 + z[2] * c2) + (z[1] * c1 + z[3] * c3);
      double d2 = (zsq[j] - 2.0 * dot) + czc;
      double lk = sqrt(d2 > 0.0 ? d2 : 0.0);
      double a = wl + w_k * lk;
      int64_t i = orig[j];
      if (cap && (n_t < cap || pair_gt(top_v[0], top_i[0], a, i))) {
        /* the heap keeps (loss, map index); the sorted position rides along */
        if (n_t == cap) {
          top_v[0] = a; top_i[0] = i; top_j[0] = j;
          for (int k = 0;;) {  /* sift down */
            int l = 2 * k + 1, r = l + 1, big = k;
            if (l < n_t && pair_gt(top_v[l], top_i[l], top_v[big], top_i[big])) big = l;
            if (r < n_t && pair_gt(top_v[r], top_i[r], top_v[big], top_i[big])) big = r;
            if (big == k) break;
            double tv = top_v[k]; top_v[k] = top_v[big]; top_v[big] = tv;
            int64_t ti = top_i[k]; top_i[k] = top_i[big]; top_i[big] = ti;
            int64_t tj = top_j[k]; top_j[k] = top_j[big]; top_j[big] = tj;
            k = big;
          }
        } else {
          int k = n_t++;
          top_v[k] = a; top_i[k] = i; top_j[k] = j;
          while (k > 0) {  /* sift up */
            int p = (k - 1) / 2;
            if (!pair_gt(top_v[k], top_i[k], top_v[p], top_i[p])) break;
            double tv = top_v[k]; top_v[k] = top_v[p]; top_v[p] = tv;
            int64_t ti = top_i[k]; top_i[k] = top_i[p]; top_i[p] = ti;
            int64_t tj = top_j[k]; top_j[k] = top_j[p]; top_j[p] = tj;
            k = p;
          }
        }
      }
      if (lt <= tol) {
        near_pairs[2 * n_near] = i;
        near_pairs[2 * n_near + 1] = j;
        near_lk[n_near++] = lk;  /* reordered below */
      }
    }
    /* The heap in ascending (loss, index) order (selection: n_t <= MAX_TOP). */
    for (int a0 = 0; a0 < n_t; a0++) {
      int best = a0;
      for (int b0 = a0 + 1; b0 < n_t; b0++)
        if (pair_gt(top_v[best], top_i[best], top_v[b0], top_i[b0])) best = b0;
      double tv = top_v[a0]; top_v[a0] = top_v[best]; top_v[best] = tv;
      int64_t ti = top_i[a0]; top_i[a0] = top_i[best]; top_i[best] = ti;
      int64_t tj = top_j[a0]; top_j[a0] = top_j[best]; top_j[best] = tj;
    }
    int tie = 0;
    for (int j = 1; j < n_t; j++)
      if (top_v[j] == top_v[j - 1]) tie = 1;
    if (n_t > n_top) n_t = n_top;
    int n_out = 0;
    int64_t out_j[MAX_TOP];
    for (int j = 0; j < n_t && n_out < n_starts; j++) {
      const double *a = Z + 4 * top_j[j];
      int ok = 1;
      for (int c = 0; c < n_out && ok; c++) {
        const double *b = Z + 4 * out_j[c];
        double d0 = a[0] - b[0], d1 = a[1] - b[1], dd2 = a[2] - b[2], d3 = a[3] - b[3];
        if (((d0 * d0 + d1 * d1) + dd2 * dd2) + d3 * d3 < min_sep2) ok = 0;
      }
      if (ok) {
        out_j[n_out] = top_j[j];
        out[n_out++] = top_i[j];
      }
    }
    /* The points within tol in map-index order (numpy's flatnonzero order), with their L_k:
     * sort the (index, position) pairs, then read L_k again by position. */
    if (n_near > 1) qsort(near_pairs, (size_t)n_near, 2 * sizeof(int64_t), cmp_pair_index);
    for (Py_ssize_t q = 0; q < n_near; q++) {
      const double *z = Z + 4 * near_pairs[2 * q + 1];
      double dot = (z[0] * c0 + z[2] * c2) + (z[1] * c1 + z[3] * c3);
      double d2 = (zsq[near_pairs[2 * q + 1]] - 2.0 * dot) + czc;
      near_lk[q] = sqrt(d2 > 0.0 ? d2 : 0.0);
      near_pairs[q] = near_pairs[2 * q];  /* compact: the indices first (q <= 2 q) */
    }
    ret = Py_BuildValue("inN", n_out, n_near, PyBool_FromLong(tie));
  }
done:
  PyBuffer_Release(&tb);
  PyBuffer_Release(&zb);
  PyBuffer_Release(&sb);
  PyBuffer_Release(&xb);
  PyBuffer_Release(&ob);
  PyBuffer_Release(&nib);
  PyBuffer_Release(&nlb);
  return ret;
}

/* ------------------------------------------------------------------------------------
 * The refinement's numpy statements per point, in the same float64 order (the sums of
 * numpy's einsum over 4 terms are (p0 + p2) + (p1 + p3), its contraction over the 16
 * cell corners runs in corner order from 0, np.prod over 4 factors in order; checked on
 * random inputs by tests/test_inverse_map_parity.py).
 */

static inline double dot4(const double *a, const double *b) {
  return (a[0] * b[0] + a[2] * b[2]) + (a[1] * b[1] + a[3] * b[3]);
}

static inline double clipd(double x, double lo, double hi) {  /* numpy's clip: x kept unless outside */
  return x < lo ? lo : (x > hi ? hi : x);
}

/* project_z of one point: to motor units, the bounds, the attainability lines, back. */
static int project4(const double *y, const double *lower, const double *upper, const double *steps,
                    const double *lines, double *out) {
  double g[4];
  for (int a = 0; a < 4; a++) g[a] = clipd(y[a] * steps[a], lower[a], upper[a]);
  double ff = g[2];
  double s_max = lines[0] - lines[1] * ff;
  g[0] = g[0] < s_max ? g[0] : s_max;
  double p_max = lines[2] - lines[3] * ff;
  g[1] = clipd(g[1], -p_max, p_max);
  int finite = 1;
  for (int a = 0; a < 4; a++) {
    if (!isfinite(g[a])) finite = 0;
    out[a] = g[a] / steps[a];
  }
  return finite;
}

/* interpolate(values (N, 5), lo, h, i_max, strides, offsets (16,), corner (16, 4) uint8,
 *             z (k, 4), k, thrust (k,), grad (k, 4)) */
static PyObject *interpolate(PyObject *self, PyObject *args) {
  Py_buffer vb, lb, hb, mb, sb, ob, cb, zb, tb, gb;
  Py_ssize_t k;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*nw*w*", &vb, &lb, &hb, &mb, &sb, &ob, &cb, &zb, &k, &tb, &gb))
    return NULL;
  PyObject *ret = NULL;
  Py_ssize_t n_nodes = vb.len / (Py_ssize_t)(5 * sizeof(double));
  if (lb.len < 32 || hb.len < 32 || mb.len < 32 || sb.len < 32 || ob.len < 16 * 8 || cb.len < 64 || k < 0 ||
      zb.len < k * 32 || tb.len < k * 8 || gb.len < k * 32) {
    PyErr_SetString(PyExc_ValueError, "interpolate: bad buffer sizes");
    goto done;
  }
  {
    const double *vals = (const double *)vb.buf, *lo = (const double *)lb.buf, *h = (const double *)hb.buf;
    const int64_t *imax = (const int64_t *)mb.buf, *stride = (const int64_t *)sb.buf, *off = (const int64_t *)ob.buf;
    const unsigned char *corner = (const unsigned char *)cb.buf;
    const double *z = (const double *)zb.buf;
    double *tout = (double *)tb.buf, *gout = (double *)gb.buf;
    for (Py_ssize_t r = 0; r < k; r++) {
      double t[4], tm[4];
      int64_t base = 0;
      for (int a = 0; a < 4; a++) {
        double u = (z[4 * r + a] - lo[a]) / h[a];
        int64_t i0 = (int64_t)floor(u);
        i0 = i0 < 0 ? 0 : (i0 > imax[a] ? imax[a] : i0);
        t[a] = clipd(u - (double)i0, 0.0, 1.0);
        tm[a] = 1.0 - t[a];
        base += i0 * stride[a];
      }
      double acc[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
      for (int c = 0; c < 16; c++) {
        const unsigned char *cc = corner + 4 * c;
        double w = cc[0] ? t[0] : tm[0];
        w = w * (cc[1] ? t[1] : tm[1]);
        w = w * (cc[2] ? t[2] : tm[2]);
        w = w * (cc[3] ? t[3] : tm[3]);
        int64_t node = base + off[c];
        if (node < 0 || node >= n_nodes) {
          PyErr_SetString(PyExc_ValueError, "interpolate: node out of range");
          goto done;
        }
        const double *v = vals + 5 * node;
        for (int j = 0; j < 5; j++) acc[j] = acc[j] + w * v[j];
      }
      tout[r] = acc[0];
      for (int j = 0; j < 4; j++) gout[4 * r + j] = acc[1 + j];
    }
    Py_INCREF(Py_None);
    ret = Py_None;
  }
done:
  PyBuffer_Release(&vb); PyBuffer_Release(&lb); PyBuffer_Release(&hb); PyBuffer_Release(&mb);
  PyBuffer_Release(&sb); PyBuffer_Release(&ob); PyBuffer_Release(&cb); PyBuffer_Release(&zb);
  PyBuffer_Release(&tb); PyBuffer_Release(&gb);
  return ret;
}

/* newton(z (k, 4), thrust (k,), grad (k, 4), zc (4,), target, lower (4,), upper (4,),
 *        steps (4,), lines (4,): stroke intercept, slope, pitch intercept, slope; k, out (k, 4))
 * -> True, or False when a projected point is not finite (the caller's numpy path raises). */
static PyObject *newton(PyObject *self, PyObject *args) {
  Py_buffer zb, tb, gb, cb, lb, ub, sb, nb, ob;
  double target;
  Py_ssize_t k;
  if (!PyArg_ParseTuple(args, "y*y*y*y*dy*y*y*y*nw*", &zb, &tb, &gb, &cb, &target, &lb, &ub, &sb, &nb, &k, &ob))
    return NULL;
  PyObject *ret = NULL;
  if (k < 0 || zb.len < k * 32 || tb.len < k * 8 || gb.len < k * 32 || cb.len < 32 || lb.len < 32 ||
      ub.len < 32 || sb.len < 32 || nb.len < 32 || ob.len < k * 32) {
    PyErr_SetString(PyExc_ValueError, "newton: bad buffer sizes");
    goto done;
  }
  {
    const double *z = (const double *)zb.buf, *tt = (const double *)tb.buf, *g = (const double *)gb.buf;
    const double *zc = (const double *)cb.buf, *lower = (const double *)lb.buf, *upper = (const double *)ub.buf;
    const double *steps = (const double *)sb.buf, *lines = (const double *)nb.buf;
    double *out = (double *)ob.buf;
    int finite = 1;
    for (Py_ssize_t r = 0; r < k; r++) {
      const double *zr = z + 4 * r, *gr = g + 4 * r;
      double *py = out + 4 * r;
      double gg = dot4(gr, gr);
      int flat = gg <= 1e-18;
      double d[4], y[4];
      for (int a = 0; a < 4; a++) d[a] = zc[a] - zr[a];
      double rr = ((target - tt[r]) - dot4(gr, d)) / (flat ? 1.0 : gg);
      for (int a = 0; a < 4; a++) y[a] = zc[a] + rr * gr[a];
      if (!project4(y, lower, upper, steps, lines, py)) finite = 0;
      int held[4], n_held = 0;
      for (int a = 0; a < 4; a++) {
        held[a] = fabs(py[a] - y[a]) > 1e-9;
        n_held += held[a];
      }
      if (n_held > 0 && n_held < 4 && !flat) {  /* hold the clipped coordinates, re-solve */
        double gf[4], base[4], e[4], q[4], py2[4];
        for (int a = 0; a < 4; a++) {
          gf[a] = held[a] ? 0.0 : gr[a];
          base[a] = held[a] ? py[a] : zc[a];
          e[a] = base[a] - zr[a];
        }
        double gff = dot4(gf, gf);
        int ok = gff > 1e-18;
        double r2 = ((target - tt[r]) - dot4(gr, e)) / (ok ? gff : 1.0);
        for (int a = 0; a < 4; a++) q[a] = base[a] + r2 * gf[a];
        if (!project4(q, lower, upper, steps, lines, py2)) finite = 0;
        if (ok)
          for (int a = 0; a < 4; a++) py[a] = py2[a];
      }
      if (flat)
        for (int a = 0; a < 4; a++) py[a] = zr[a];
    }
    ret = PyBool_FromLong(finite);
  }
done:
  PyBuffer_Release(&zb); PyBuffer_Release(&tb); PyBuffer_Release(&gb); PyBuffer_Release(&cb);
  PyBuffer_Release(&lb); PyBuffer_Release(&ub); PyBuffer_Release(&sb); PyBuffer_Release(&nb);
  PyBuffer_Release(&ob);
  return ret;
}

/* scaled(cur (k, 4), nxt (k, 4), scales (n_s,), lower, upper, steps, lines, k, out (n_s k, 4))
 * -> True, or False when a point is not finite: block s of out is project_z(cur + a_s (nxt - cur)). */
static PyObject *scaled(PyObject *self, PyObject *args) {
  Py_buffer cb, nb, ab, lb, ub, sb, lnb, ob;
  Py_ssize_t k;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*nw*", &cb, &nb, &ab, &lb, &ub, &sb, &lnb, &k, &ob)) return NULL;
  PyObject *ret = NULL;
  Py_ssize_t n_s = ab.len / (Py_ssize_t)sizeof(double);
  if (k < 0 || cb.len < k * 32 || nb.len < k * 32 || lb.len < 32 || ub.len < 32 || sb.len < 32 ||
      lnb.len < 32 || ob.len < n_s * k * 32) {
    PyErr_SetString(PyExc_ValueError, "scaled: bad buffer sizes");
    goto done;
  }
  {
    const double *cur = (const double *)cb.buf, *nxt = (const double *)nb.buf, *sc = (const double *)ab.buf;
    double *out = (double *)ob.buf;
    int finite = 1;
    for (Py_ssize_t q = 0; q < n_s; q++)
      for (Py_ssize_t r = 0; r < k; r++) {
        double y[4];
        for (int a = 0; a < 4; a++) y[a] = cur[4 * r + a] + sc[q] * (nxt[4 * r + a] - cur[4 * r + a]);
        if (!project4(y, (const double *)lb.buf, (const double *)ub.buf, (const double *)sb.buf,
                      (const double *)lnb.buf, out + 4 * (q * k + r)))
          finite = 0;
      }
    ret = PyBool_FromLong(finite);
  }
done:
  PyBuffer_Release(&cb); PyBuffer_Release(&nb); PyBuffer_Release(&ab); PyBuffer_Release(&lb);
  PyBuffer_Release(&ub); PyBuffer_Release(&sb); PyBuffer_Release(&lnb); PyBuffer_Release(&ob);
  return ret;
}

static PyMethodDef methods[] = {
    {"choose", choose, METH_VARARGS, "The map searcher's warm-start indices in one pass (see the file's header)."},
    {"interpolate", interpolate, METH_VARARGS, "ThrustMap.interpolate's statements per point."},
    {"newton", newton, METH_VARARGS, "ThrustMapSearcher.newton_steps' statements per point."},
    {"scaled", scaled, METH_VARARGS, "The projected scaled Newton steps of a refinement call."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_map_starts",
                                    "The map searcher's warm starts in one pass (optional C kernel).", -1, methods};

PyMODINIT_FUNC PyInit__map_starts(void) { return PyModule_Create(&module); }
