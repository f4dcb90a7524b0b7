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
 * ((d0^2 + d1^2) + d2^2) + d3^2); and the n_nearest points of least L_k among those with
 * L_t <= tol, in ascending L_k.
 *
 * Ties: equal values are ordered by the lower map index first, in the ranked losses and in
 * the nearest L_k (the order ThrustMapSearcher._warm_starts_numpy defines, not numpy's
 * argpartition order, which differs between CPUs: its AVX-512 selection picks other tied
 * points than its generic introselect). On the grid, points at equal distance from the
 * current gait are common, so the rule matters. When n_nearest + 1 exceeds MAX_TOP the
 * caller gets all points with L_t <= tol in map-index order with their L_k (near_full) and
 * orders them itself by the same rule.
 *
 * Pruning (the result is that of a pass over all m points, for a fraction of the reads):
 * the ranked losses visit the map in boxes of grid nodes (ThrustMap.blocks) in ascending
 * order of a lower bound of a over the box (from its thrust range and its distance from
 * z_c, less a margin for rounding), stopping where the bound exceeds the largest ranked
 * loss; within a box the points are sorted by thrust and visited outwards from the target
 * while w_t L_t alone does not exceed it. The points with L_t <= tol are a contiguous run
 * of the map sorted by thrust.
 *
 * The dot product's order is the one OpenBLAS's matrix-vector kernel gives numpy's
 * ``z @ z_c`` for 4 columns (the two halves of a 4-vector added pairwise; equal bits on
 * every row, checked on the map), and |z_c|^2 comes from numpy, so L_k has the numpy
 * path's bits and the ranking is the same. That matters: on the grid, points at equal
 * distance from the current gait are common, and their order is decided by the last bit.
 * Another BLAS may round z @ z_c otherwise; then the two paths can order such ties
 * differently (the chosen points are the map's own values either way).
 *
 * choose(T, Z, zsq, orig, mZ, mzsq, bT, bZ, bzsq, borig, bstart, bbox, radius, target,
 *        zc0..zc3, czc, w_t, w_k, n_top, n_starts, min_sep2, tol, n_nearest, out, near_idx, near_lk)
 *   -> (n_out, n_near, near_full)
 *   T (m,) ascending, zsq (m,) and Z (m, 4) in the same order, float64 C-contiguous; orig
 *   int64 (m,): each point's map index; mZ, mzsq: Z and zsq in map order; bT, bZ, bzsq,
 *   borig: the same in block order, block b at bstart[b] .. bstart[b + 1] - 1 (int64 (b + 1,)),
 *   bbox (b, 10): its (T min, T max, z min (4), z max (4)); radius: max |z| (steps); out int64
 *   (>= n_starts): map indices; near_idx int64 (m,), near_lk float64 (m,): on return the
 *   n_near nearest map indices in order (near_full false), or all n_near points with
 *   L_t <= tol in map-index order and their L_k (near_full true: n_nearest too large).
 * Compiled with -fno-math-errno so that sqrt vectorises (no effect on its values).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define MAX_TOP 256

/* (value, index) pairs ordered lexicographically: the ranked losses' order (ties: the
 * lower index first). The ranked list is a max-heap of the cap smallest pairs seen. */
static inline int pair_gt(double va, int64_t ia, double vb, int64_t ib) {
  return va > vb || (va == vb && ia > ib);
}

/* A min-heap of blocks by lower bound (the block visit's order). */
static void block_sift_down(double *lb, int64_t *id, Py_ssize_t n, Py_ssize_t k) {
  for (;;) {
    Py_ssize_t l = 2 * k + 1, r = l + 1, small = k;
    if (l < n && lb[l] < lb[small]) small = l;
    if (r < n && lb[r] < lb[small]) small = r;
    if (small == k) return;
    double tv = lb[k]; lb[k] = lb[small]; lb[small] = tv;
    int64_t ti = id[k]; id[k] = id[small]; id[small] = ti;
    k = small;
  }
}

/* The map point at position j of the arrays Z, zsq: its L_k from z_c (the numpy path's bits). */
static inline double point_lk(const double *Z, const double *zsq, Py_ssize_t j, double c0, double c1,
                              double c2, double c3, double czc) {
  const double *z = Z + 4 * j;
  double dot = (z[0] * c0 + z[2] * c2) + (z[1] * c1 + z[3] * c3);
  double d2 = (zsq[j] - 2.0 * dot) + czc;
  return sqrt(d2 > 0.0 ? d2 : 0.0);
}

static PyObject *choose(PyObject *self, PyObject *args) {
  Py_buffer tb, zb, sb, xb, mzb, msb, btb, bzb, bsb, bxb, bstb, bbb, ob, nib, nlb;
  double target, c0, c1, c2, c3, czc, w_t, w_k, min_sep2, tol, radius;
  int n_top, n_starts, n_nearest;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*y*y*y*dddddddddiiddiw*w*w*", &tb, &zb, &sb, &xb, &mzb, &msb, &btb, &bzb, &bsb,
                        &bxb, &bstb, &bbb, &radius, &target, &c0, &c1, &c2, &c3, &czc, &w_t, &w_k, &n_top,
                        &n_starts, &min_sep2, &tol, &n_nearest, &ob, &nib, &nlb))
    return NULL;
  PyObject *ret = NULL;
  double *blb = NULL;
  int64_t *bid = NULL;
  Py_ssize_t m = tb.len / (Py_ssize_t)sizeof(double);
  Py_ssize_t nb = bstb.len / (Py_ssize_t)sizeof(int64_t) - 1;
  if (zb.len < m * 4 * (Py_ssize_t)sizeof(double) || sb.len < m * (Py_ssize_t)sizeof(double) ||
      xb.len < m * (Py_ssize_t)sizeof(int64_t) || mzb.len < zb.len || msb.len < sb.len || btb.len != tb.len || bzb.len < zb.len || bsb.len < sb.len ||
      bxb.len < xb.len || nb < 0 || bbb.len < nb * 10 * (Py_ssize_t)sizeof(double) ||
      n_top < 0 || n_top >= MAX_TOP || n_starts < 0 || n_nearest < 0 ||
      ob.len < (Py_ssize_t)n_starts * (Py_ssize_t)sizeof(int64_t) ||
      nib.len < m * (Py_ssize_t)sizeof(int64_t) || nlb.len < m * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "choose: bad buffer sizes or counts");
    goto done;
  }
  {
    /* T ascending (the map sorted by thrust), Z and zsq in that order, orig[j] the map
     * index of sorted point j; bT, bZ, bzsq, borig the same points in block order, block b
     * at positions bstart[b] .. bstart[b + 1] - 1 with its bounds bbox[b] = (T min, T max,
     * z min (4), z max (4)). */
    const double *T = (const double *)tb.buf, *Z = (const double *)zb.buf, *zsq = (const double *)sb.buf;
    const int64_t *orig = (const int64_t *)xb.buf;
    const double *mZ = (const double *)mzb.buf, *mzsq = (const double *)msb.buf;
    const double *bT = (const double *)btb.buf, *bZ = (const double *)bzb.buf, *bzsq = (const double *)bsb.buf;
    const int64_t *borig = (const int64_t *)bxb.buf, *bstart = (const int64_t *)bstb.buf;
    const double *bbox = (const double *)bbb.buf;
    int64_t *out = (int64_t *)ob.buf, *near_pairs = (int64_t *)nib.buf;  /* map indices */
    double *near_lk = (double *)nlb.buf;
    double top_v[MAX_TOP];
    int64_t top_i[MAX_TOP], top_j[MAX_TOP];
    int n_t = 0;
    Py_ssize_t n_near = 0;
    if (n_top > m) n_top = (int)m;
    int cap = n_top;
    for (Py_ssize_t b = 0; b < nb; b++)
      if (bstart[b] < 0 || bstart[b] > bstart[b + 1] || bstart[b + 1] > m) {
        PyErr_SetString(PyExc_ValueError, "choose: bad block starts");
        goto done;
      }
    /* 1. The ranked losses: the cap smallest (a, map index) pairs over all points, visiting
     * the blocks in ascending lower bound of their a and stopping where the bound exceeds the
     * heap's largest loss (no later point can enter: its a >= the bound). The heap ends with
     * the same pairs as a pass over every point, in any order of visit.
     *
     * The bound: a = w_t L_t + w_k L_k with L_t >= the distance of the target from the
     * block's thrust range (exactly, in floats: rounding is monotone) and L_k >= the
     * distance of z_c from the block's box less the rounding of L_k's formula (|z|^2 - 2 z.z_c
     * + |z_c|^2 loses at most a few ulp of (|z| + |z_c|)^2; 1e-14 of it is ~15 times that),
     * then shrunk by 1e-9 for the rounding of the bound's own arithmetic. */
    if (cap && nb) {
      blb = (double *)malloc((size_t)nb * sizeof(double));
      bid = (int64_t *)malloc((size_t)nb * sizeof(int64_t));
      if (!blb || !bid) {
        PyErr_NoMemory();
        goto done;
      }
      double rc = radius + sqrt(czc);
      double err2 = 1e-14 * rc * rc;
      double c[4] = {c0, c1, c2, c3};
      for (Py_ssize_t b = 0; b < nb; b++) {
        const double *bb = bbox + 10 * b;
        double dt = bb[0] - target;
        if (target - bb[1] > dt) dt = target - bb[1];
        if (dt < 0.0) dt = 0.0;
        double dk2 = 0.0;
        for (int a = 0; a < 4; a++) {
          double e = bb[2 + a] - c[a];
          if (c[a] - bb[6 + a] > e) e = c[a] - bb[6 + a];
          if (e > 0.0) dk2 += e * e;
        }
        dk2 -= err2;
        double dk = dk2 > 0.0 ? sqrt(dk2) : 0.0;
        blb[b] = (w_t * dt + w_k * dk) * (1.0 - 1e-9);
        bid[b] = b;
      }
      for (Py_ssize_t k = nb / 2; k-- > 0;) block_sift_down(blb, bid, nb, k);
      Py_ssize_t n_heap = nb;
      while (n_heap > 0) {
        if (n_t == cap && blb[0] > top_v[0]) break;
        int64_t b = bid[0];
        blb[0] = blb[n_heap - 1];
        bid[0] = bid[n_heap - 1];
        n_heap--;
        block_sift_down(blb, bid, n_heap, 0);
        /* within the block the points are sorted by thrust: from the target's place
         * outwards in ascending L_t, up to where w_t L_t alone exceeds the heap's largest */
        Py_ssize_t lo = bstart[b], hi = bstart[b + 1], end = hi;
        while (lo < hi) {
          Py_ssize_t mid = lo + (hi - lo) / 2;
          if (bT[mid] < target) lo = mid + 1; else hi = mid;
        }
        Py_ssize_t left = lo - 1, right = lo;
        while (left >= bstart[b] || right < end) {
          double lt_l = left >= bstart[b] ? fabs(target - bT[left]) : INFINITY;
          double lt_r = right < end ? fabs(target - bT[right]) : INFINITY;
          Py_ssize_t j;
          double lt;
          if (lt_l <= lt_r) { j = left--; lt = lt_l; } else { j = right++; lt = lt_r; }
          double wl = w_t * lt;
          if (n_t == cap && wl > top_v[0]) break;  /* a >= wl, and so for the rest of the block */
          double a = wl + w_k * point_lk(bZ, bzsq, j, c0, c1, c2, c3, czc);
          int64_t i = borig[j];
          if (n_t < cap || pair_gt(top_v[0], top_i[0], a, i)) {
            /* the heap keeps (loss, map index); the block-order position rides along */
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
        }
      }
    }
    /* 2. The points with L_t <= tol: a contiguous run of the thrust-sorted map around the
     * target's place (fl(|target - T|) is monotone on either side of the target). The caller
     * wants the n_nearest of them of least L_k in ascending (L_k, map index) order: chosen
     * here (sel: the smallest pairs, kept sorted while walking) unless n_nearest > MAX_TOP,
     * when the caller gets the whole run. */
    int near_full = 0;
    if (n_nearest > 0) {
      Py_ssize_t lo = 0, hi = m;
      while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (T[mid] < target) lo = mid + 1; else hi = mid;
      }
      Py_ssize_t first = lo, last_j = lo;  /* the run: first .. last_j - 1 */
      while (first > 0 && fabs(target - T[first - 1]) <= tol) first--;
      while (last_j < m && fabs(target - T[last_j]) <= tol) last_j++;
      n_near = last_j - first;
      int k_sel = n_nearest <= MAX_TOP ? n_nearest : 0;
      double sel_v[MAX_TOP];
      int64_t sel_i[MAX_TOP];
      int n_sel = 0;
      if (k_sel) {
        for (Py_ssize_t j = first; j < last_j; j++) {
          double v = point_lk(Z, zsq, j, c0, c1, c2, c3, czc);
          int64_t iv = orig[j];
          if (n_sel == k_sel && !pair_gt(sel_v[n_sel - 1], sel_i[n_sel - 1], v, iv)) continue;
          int k = n_sel < k_sel ? n_sel++ : n_sel - 1;
          while (k > 0 && pair_gt(sel_v[k - 1], sel_i[k - 1], v, iv)) {  /* insertion: ascending pairs */
            sel_v[k] = sel_v[k - 1]; sel_i[k] = sel_i[k - 1];
            k--;
          }
          sel_v[k] = v; sel_i[k] = iv;
        }
      } else {
        near_full = 1;
      }
      if (!near_full) {
        int n_keep = n_sel < n_nearest ? n_sel : n_nearest;
        for (int k = 0; k < n_keep; k++) near_pairs[k] = sel_i[k];
        n_near = n_keep;
      } else {  /* the run in map-index order (numpy's flatnonzero order): a bit per map point */
        Py_ssize_t n_words = (m + 63) / 64;
        uint64_t *bits = (uint64_t *)calloc((size_t)n_words, sizeof(uint64_t));
        if (!bits) {
          PyErr_NoMemory();
          goto done;
        }
        for (Py_ssize_t j = first; j < last_j; j++) bits[orig[j] >> 6] |= (uint64_t)1 << (orig[j] & 63);
        Py_ssize_t q = 0;
        for (Py_ssize_t w = 0; w < n_words; w++)
          for (uint64_t word = bits[w]; word; word &= word - 1) {
            int64_t i = 64 * w + __builtin_ctzll(word);
            near_pairs[q] = i;
            near_lk[q++] = point_lk(mZ, mzsq, i, c0, c1, c2, c3, czc);
          }
        free(bits);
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
    int n_rank = n_t > n_top ? n_top : n_t;
    int n_out = 0;
    int64_t out_j[MAX_TOP];
    for (int j = 0; j < n_rank && n_out < n_starts; j++) {
      const double *a = bZ + 4 * top_j[j];
      int ok = 1;
      for (int c = 0; c < n_out && ok; c++) {
        const double *b = bZ + 4 * out_j[c];
        double d0 = a[0] - b[0], d1 = a[1] - b[1], dd2 = a[2] - b[2], d3 = a[3] - b[3];
        if (((d0 * d0 + d1 * d1) + dd2 * dd2) + d3 * d3 < min_sep2) ok = 0;
      }
      if (ok) {
        out_j[n_out] = top_j[j];
        out[n_out++] = top_i[j];
      }
    }
    ret = Py_BuildValue("inN", n_out, n_near, PyBool_FromLong(near_full));
  }
done:
  free(blb);
  free(bid);
  PyBuffer_Release(&tb);
  PyBuffer_Release(&zb);
  PyBuffer_Release(&sb);
  PyBuffer_Release(&xb);
  PyBuffer_Release(&mzb);
  PyBuffer_Release(&msb);
  PyBuffer_Release(&btb);
  PyBuffer_Release(&bzb);
  PyBuffer_Release(&bsb);
  PyBuffer_Release(&bxb);
  PyBuffer_Release(&bstb);
  PyBuffer_Release(&bbb);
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

/* The grid of ThrustMap.interpolate and the domain of project_z, as the row functions read them. */
typedef struct {
  const double *vals;  /* (n_nodes, 5): thrust and gradient per node */
  Py_ssize_t n_nodes;
  double lo[4], h[4];
  int64_t imax[4], stride[4], off[16];
  unsigned char corner[64];
} grid_t;

typedef struct {
  double lower[4], upper[4], steps[4], lines[4];
} domain_t;

/* ThrustMap.interpolate of one point z (4,): thrust *t, gradient g (4,). 0: a node out of range. */
static int interp_row(const grid_t *gr, const double *z, double *t_out, double *g_out) {
  double t[4], tm[4];
  int64_t base = 0;
  for (int a = 0; a < 4; a++) {
    double u = (z[a] - gr->lo[a]) / gr->h[a];
    int64_t i0 = (int64_t)floor(u);
    i0 = i0 < 0 ? 0 : (i0 > gr->imax[a] ? gr->imax[a] : i0);
    t[a] = clipd(u - (double)i0, 0.0, 1.0);
    tm[a] = 1.0 - t[a];
    base += i0 * gr->stride[a];
  }
  double acc[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
  for (int c = 0; c < 16; c++) {
    const unsigned char *cc = gr->corner + 4 * c;
    double w = cc[0] ? t[0] : tm[0];
    w = w * (cc[1] ? t[1] : tm[1]);
    w = w * (cc[2] ? t[2] : tm[2]);
    w = w * (cc[3] ? t[3] : tm[3]);
    int64_t node = base + gr->off[c];
    if (node < 0 || node >= gr->n_nodes) return 0;
    const double *v = gr->vals + 5 * node;
    for (int j = 0; j < 5; j++) acc[j] = acc[j] + w * v[j];
  }
  *t_out = acc[0];
  for (int j = 0; j < 4; j++) g_out[j] = acc[1 + j];
  return 1;
}

/* ThrustMapSearcher._newton_steps_numpy of one point zr (4,) with thrust tt and gradient gr
 * (4,), into py (4,). Returns 0 when a projected point is not finite. */
static int newton_row(const double *zr, double tt, const double *gr, const double *zc, double target,
                      const domain_t *d, double *py) {
  int finite = 1;
  double gg = dot4(gr, gr);
  int flat = gg <= 1e-18;
  double dz[4], y[4];
  for (int a = 0; a < 4; a++) dz[a] = zc[a] - zr[a];
  double rr = ((target - tt) - dot4(gr, dz)) / (flat ? 1.0 : gg);
  for (int a = 0; a < 4; a++) y[a] = zc[a] + rr * gr[a];
  if (!project4(y, d->lower, d->upper, d->steps, d->lines, py)) finite = 0;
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
    double r2 = ((target - tt) - dot4(gr, e)) / (ok ? gff : 1.0);
    for (int a = 0; a < 4; a++) q[a] = base[a] + r2 * gf[a];
    if (!project4(q, d->lower, d->upper, d->steps, d->lines, py2)) finite = 0;
    if (ok)
      for (int a = 0; a < 4; a++) py[a] = py2[a];
  }
  if (flat)
    for (int a = 0; a < 4; a++) py[a] = zr[a];
  return finite;
}

/* project_z(cur + a (nxt - cur)) of one point into out (4,); 0 when not finite. */
static int scaled_row(const double *cur, const double *nxt, double a, const domain_t *d, double *out) {
  double y[4];
  for (int c = 0; c < 4; c++) y[c] = cur[c] + a * (nxt[c] - cur[c]);
  return project4(y, d->lower, d->upper, d->steps, d->lines, out);
}

static void domain_from(domain_t *d, const double *lower, const double *upper, const double *steps,
                        const double *lines) {
  for (int a = 0; a < 4; a++) {
    d->lower[a] = lower[a]; d->upper[a] = upper[a]; d->steps[a] = steps[a]; d->lines[a] = lines[a];
  }
}

/* A start still live for the next refinement step: farther than tol (N) from the target, and
 * moved in its last step (some |z - z0| > 1e-12), ThrustMapSearcher._refine's mask. */
static inline int live_row(const double *z, const double *z0, double t, double target, double tol) {
  int moved = 0;
  for (int a = 0; a < 4; a++) moved |= fabs(z[a] - z0[a]) > 1e-12;
  return fabs(target - t) > tol && moved;
}

/* The refinement of one live start, ThrustMapSearcher._refine's statements per row: the map's
 * gradient at z corrected along s = z - z0 by the secant condition g . s = T(z) - T(z0) (t1,
 * t0), the Newton step from z into cand + 4 q and the projected scaled steps into the blocks
 * of kl rows after it. 1; 0 when a point is not finite; -1 when a node is out of range. */
static int refine_row(const grid_t *gr, const domain_t *d, const double *scales, Py_ssize_t n_s, const double *z,
                      const double *z0, double t1, double t0, const double *zc, double target, double *cand,
                      Py_ssize_t kl, Py_ssize_t q) {
  double t, g[4], sv[4];
  if (!interp_row(gr, z, &t, g)) return -1;
  for (int a = 0; a < 4; a++) sv[a] = z[a] - z0[a];
  double ss = dot4(sv, sv);
  int sec = ss > 1e-18;
  double corr = ((t1 - t0) - dot4(g, sv)) / (sec ? ss : 1.0);
  double w = sec ? corr : 0.0;  /* the correction computed (and added times 0) on every row, as np.where */
  for (int a = 0; a < 4; a++) g[a] = g[a] + w * sv[a];
  double *nxt = cand + 4 * q;
  int finite = newton_row(z, t1, g, zc, target, d, nxt);
  for (Py_ssize_t i = 0; i < n_s; i++)
    if (!scaled_row(z, nxt, scales[i], d, cand + 4 * ((1 + i) * kl + q))) finite = 0;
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
  if (lb.len < 32 || hb.len < 32 || mb.len < 32 || sb.len < 32 || ob.len < 16 * 8 || cb.len < 64 || k < 0 ||
      zb.len < k * 32 || tb.len < k * 8 || gb.len < k * 32) {
    PyErr_SetString(PyExc_ValueError, "interpolate: bad buffer sizes");
    goto done;
  }
  {
    grid_t gr;
    gr.vals = (const double *)vb.buf;
    gr.n_nodes = vb.len / (Py_ssize_t)(5 * sizeof(double));
    for (int a = 0; a < 4; a++) {
      gr.lo[a] = ((const double *)lb.buf)[a]; gr.h[a] = ((const double *)hb.buf)[a];
      gr.imax[a] = ((const int64_t *)mb.buf)[a]; gr.stride[a] = ((const int64_t *)sb.buf)[a];
    }
    for (int c = 0; c < 16; c++) gr.off[c] = ((const int64_t *)ob.buf)[c];
    for (int c = 0; c < 64; c++) gr.corner[c] = ((const unsigned char *)cb.buf)[c];
    const double *z = (const double *)zb.buf;
    double *tout = (double *)tb.buf, *gout = (double *)gb.buf;
    for (Py_ssize_t r = 0; r < k; r++)
      if (!interp_row(&gr, z + 4 * r, tout + r, gout + 4 * r)) {
        PyErr_SetString(PyExc_ValueError, "interpolate: node out of range");
        goto done;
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
    domain_t d;
    domain_from(&d, (const double *)lb.buf, (const double *)ub.buf, (const double *)sb.buf, (const double *)nb.buf);
    double *out = (double *)ob.buf;
    int finite = 1;
    for (Py_ssize_t r = 0; r < k; r++)
      if (!newton_row(z + 4 * r, tt[r], g + 4 * r, (const double *)cb.buf, target, &d, out + 4 * r)) finite = 0;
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
    domain_t d;
    domain_from(&d, (const double *)lb.buf, (const double *)ub.buf, (const double *)sb.buf, (const double *)lnb.buf);
    double *out = (double *)ob.buf;
    int finite = 1;
    for (Py_ssize_t q = 0; q < n_s; q++)
      for (Py_ssize_t r = 0; r < k; r++)
        if (!scaled_row(cur + 4 * r, nxt + 4 * r, sc[q], &d, out + 4 * (q * k + r))) finite = 0;
    ret = PyBool_FromLong(finite);
  }
done:
  PyBuffer_Release(&cb); PyBuffer_Release(&nb); PyBuffer_Release(&ab); PyBuffer_Release(&lb);
  PyBuffer_Release(&ub); PyBuffer_Release(&sb); PyBuffer_Release(&lnb); PyBuffer_Release(&ob);
  return ret;
}

/* ------------------------------------------------------------------------------------
 * ThrustMapSearcher._run's own statements between its forward calls, fused (one call each
 * instead of some 10 to 30 numpy calls), with the row functions above. The constants come
 * in one float64 array ctx (ThrustMapSearcher._kernel_ctx), in this layout:
 *   [0:4] lo, [4:8] h, [8:12] i_max, [12:16] strides, [16:32] corner offsets (small
 *   integers, exact in float64), [32:96] corner flags (0/1), [96:100] motor lower,
 *   [100:104] upper, [104:108] step sizes, [108:112] the lines, [112:] the step scales.
 */
#define CTX_LEN 112

static int ctx_from(const Py_buffer *vb, const Py_buffer *cb, grid_t *gr, domain_t *d, const double **scales,
                    Py_ssize_t *n_s) {
  const double *c = (const double *)cb->buf;
  Py_ssize_t n = cb->len / (Py_ssize_t)sizeof(double);
  if (n < CTX_LEN || vb->len % (Py_ssize_t)(5 * sizeof(double))) {
    PyErr_SetString(PyExc_ValueError, "map kernel: bad context");
    return 0;
  }
  gr->vals = (const double *)vb->buf;
  gr->n_nodes = vb->len / (Py_ssize_t)(5 * sizeof(double));
  for (int a = 0; a < 4; a++) {
    gr->lo[a] = c[a]; gr->h[a] = c[4 + a];
    gr->imax[a] = (int64_t)c[8 + a]; gr->stride[a] = (int64_t)c[12 + a];
  }
  for (int k = 0; k < 16; k++) gr->off[k] = (int64_t)c[16 + k];
  for (int k = 0; k < 64; k++) gr->corner[k] = c[32 + k] != 0.0;
  domain_from(d, c + 96, c + 100, c + 104, c + 108);
  *scales = c + CTX_LEN;
  *n_s = n - CTX_LEN;
  return 1;
}

/* start_points(values, ctx, own (n_own, 4), z_map (s, 4), t_map (s,), zc (4,), target, out (2 n, 4))
 * -> True, or False when a point is not finite; n = n_own + s.
 *
 * The first call's points: the starts (own rows, then the map's) in out[:n] and the first
 * Newton step of each in out[n:], the step of an own row from the map's interpolated thrust,
 * of a map row from the map point's own thrust t_map (the numpy path's np.vstack of the
 * starts, one interpolation of them, np.concatenate of the thrusts, newton_steps). */
static PyObject *start_points(PyObject *self, PyObject *args) {
  Py_buffer vb, cb, ob_own, zmb, tmb, zcb, outb;
  double target;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*dw*", &vb, &cb, &ob_own, &zmb, &tmb, &zcb, &target, &outb)) return NULL;
  PyObject *ret = NULL;
  {
    grid_t gr;
    domain_t d;
    const double *scales;
    Py_ssize_t n_s;
    if (!ctx_from(&vb, &cb, &gr, &d, &scales, &n_s)) goto done;
    Py_ssize_t n_own = ob_own.len / 32, s = tmb.len / 8, n = n_own + s;
    if (ob_own.len % 32 || zmb.len != 32 * s || zcb.len < 32 || outb.len < 2 * n * 32) {
      PyErr_SetString(PyExc_ValueError, "start_points: bad buffer sizes");
      goto done;
    }
    const double *own = (const double *)ob_own.buf, *zm = (const double *)zmb.buf, *tm = (const double *)tmb.buf;
    const double *zc = (const double *)zcb.buf;
    double *out = (double *)outb.buf;
    int finite = 1;
    for (Py_ssize_t r = 0; r < n; r++) {
      const double *z = r < n_own ? own + 4 * r : zm + 4 * (r - n_own);
      double t, g[4];
      for (int a = 0; a < 4; a++) out[4 * r + a] = z[a];
      if (!interp_row(&gr, z, &t, g)) {
        PyErr_SetString(PyExc_ValueError, "start_points: node out of range");
        goto done;
      }
      if (!newton_row(z, r < n_own ? t : tm[r - n_own], g, zc, target, &d, out + 4 * (n + r))) finite = 0;
    }
    ret = PyBool_FromLong(finite);
  }
done:
  PyBuffer_Release(&vb); PyBuffer_Release(&cb); PyBuffer_Release(&ob_own); PyBuffer_Release(&zmb);
  PyBuffer_Release(&tmb); PyBuffer_Release(&zcb); PyBuffer_Release(&outb);
  return ret;
}

/* refine(values, ctx, prev_z (k, 4), prev_t (k,), cur_z (k, 4), cur_t (k,), zc (4,), target, tol,
 *        cand (k (1 + n_s), 4), live_z (k, 4), live_t (k,)) -> kl, or -1 when a point is not finite
 *
 * One refinement step of every live start: the rows with |target - cur_t| > tol that moved
 * (some |cur_z - prev_z| > 1e-12), kl of them in order; their cur_z, cur_t into live_z[:kl],
 * live_t[:kl] (the next step's previous points); the map's gradient at cur_z with the secant
 * correction along s = cur_z - prev_z, the Newton step from cur_z into cand[:kl] and the
 * projected scaled steps cur_z + a (step - cur_z) of each scale a into the next blocks of kl
 * rows (the numpy path's statements, corr computed and added (times 0) on every row as
 * np.where does). kl = 0: no start is live, nothing written but nothing needed. */
static PyObject *refine(PyObject *self, PyObject *args) {
  Py_buffer vb, cb, pzb, ptb, czb, ctb, zcb, candb, lzb, ltb;
  double target, tol;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*ddw*w*w*", &vb, &cb, &pzb, &ptb, &czb, &ctb, &zcb, &target, &tol,
                        &candb, &lzb, &ltb))
    return NULL;
  PyObject *ret = NULL;
  {
    grid_t gr;
    domain_t d;
    const double *scales;
    Py_ssize_t n_s;
    if (!ctx_from(&vb, &cb, &gr, &d, &scales, &n_s)) goto done;
    Py_ssize_t k = ctb.len / 8;
    if (pzb.len != 32 * k || ptb.len != 8 * k || czb.len != 32 * k || zcb.len < 32 ||
        candb.len < (1 + n_s) * k * 32 || lzb.len < 32 * k || ltb.len < 8 * k) {
      PyErr_SetString(PyExc_ValueError, "refine: bad buffer sizes");
      goto done;
    }
    const double *pz = (const double *)pzb.buf, *pt = (const double *)ptb.buf;
    const double *cz = (const double *)czb.buf, *ct = (const double *)ctb.buf, *zc = (const double *)zcb.buf;
    double *cand = (double *)candb.buf, *lz = (double *)lzb.buf, *lt = (double *)ltb.buf;
    Py_ssize_t kl = 0;
    for (Py_ssize_t r = 0; r < k; r++) {
      if (live_row(cz + 4 * r, pz + 4 * r, ct[r], target, tol)) {
        for (int a = 0; a < 4; a++) lz[4 * kl + a] = cz[4 * r + a];
        lt[kl++] = ct[r];
      }
    }
    int finite = 1;
    for (Py_ssize_t q = 0, r = 0; r < k; r++) {
      if (!live_row(cz + 4 * r, pz + 4 * r, ct[r], target, tol)) continue;
      int f = refine_row(&gr, &d, scales, n_s, cz + 4 * r, pz + 4 * r, ct[r], pt[r], zc, target, cand, kl, q);
      if (f < 0) {
        PyErr_SetString(PyExc_ValueError, "refine: node out of range");
        goto done;
      }
      if (!f) finite = 0;
      q++;
    }
    ret = PyLong_FromSsize_t(finite ? kl : -1);
  }
done:
  PyBuffer_Release(&vb); PyBuffer_Release(&cb); PyBuffer_Release(&pzb); PyBuffer_Release(&ptb);
  PyBuffer_Release(&czb); PyBuffer_Release(&ctb); PyBuffer_Release(&zcb); PyBuffer_Release(&candb);
  PyBuffer_Release(&lzb); PyBuffer_Release(&ltb);
  return ret;
}

/* ------------------------------------------------------------------------------------
 * The whole search after the warm starts, in one call: ThrustMapSearcher._run with the
 * Objective's cache, terms and the searcher's thrust memo (Objective.seed, terms, the
 * direct kernel call of finsim.controllers.inverse._pattern through its capsule
 * "_DIRECT_API"), and the start's and the answer's terms that Searcher.search and
 * Objective.result read, each statement as in Python (the same cache keys, batches, float
 * operations and order; tests/test_inverse_map_parity.py compares every SearchResult field).
 *
 * run(values, ctx, own (n_own, 4), z_map (s, 4), t_map (s,), zc (4,), target, w_t, w_k, keep,
 *     max_iterations, tol, max_evals, gbuf, tbuf, spec, memo, err, trim, memo_size, bounds)
 *   -> (z0, z1, z2, z3, loss, thrust, L_t, L_k, start loss, start thrust, start L_t, start L_k,
 *       n_iterations, n_evals, n_calls) of the best point (before Searcher.search's check
 *       against the start, own[0]), or None where the Python path must run instead (a point
 *       not finite, a node out of range, a non-finite map thrust: it raises naming it) */
typedef struct {
  int version;
  size_t size;
  int (*init)(void *, PyObject *, PyObject *, PyObject *, PyObject *, Py_ssize_t, PyObject *);
  int (*thrust)(void *, const double *, Py_ssize_t, double *, double *, double *);
  void (*release)(void *);
} direct_api_t; /* _pattern.c's table (version 1), written again here */

static const direct_api_t *direct_api;

#define RUN_CACHE 1024 /* the cache's first capacity (a search makes ~30 entries; grown as needed) */
#define RUN_BATCH 96   /* points of one terms call (the direct call's bound) */

typedef struct {
  double (*k)[4], *t; /* the cache: cap entries, n used */
  Py_ssize_t n, cap;
  long long n_evals, n_calls;
  const double *zc, *steps;
  double target, w_t, w_k;
  void *direct;
  double *gbuf, *tbuf;
} run_t;

static inline void run_key(const double *z, double *k) { /* Objective.keys: np.round(z, 9) + 0.0 */
  for (int a = 0; a < 4; a++) k[a] = rint(z[a] * 1e9) / 1e9 + 0.0;
}

static Py_ssize_t run_find(const run_t *r, const double *k) {
  for (Py_ssize_t i = 0; i < r->n; i++)
    if (r->k[i][0] == k[0] && r->k[i][1] == k[1] && r->k[i][2] == k[2] && r->k[i][3] == k[3]) return i;
  return -1;
}

/* room for `need` cache entries (the Python cache has no bound): 1, or 0 with MemoryError */
static int run_reserve(run_t *r, Py_ssize_t need) {
  if (need <= r->cap) return 1;
  Py_ssize_t cap = r->cap;
  while (cap < need) cap *= 2;
  double(*k)[4] = (double(*)[4])realloc(r->k, sizeof(double) * 4 * (size_t)cap);
  if (k) r->k = k;
  double *t = k ? (double *)realloc(r->t, sizeof(double) * (size_t)cap) : NULL;
  if (!t) {
    PyErr_NoMemory();
    return 0;
  }
  r->t = t;
  r->cap = cap;
  return 1;
}

/* Objective.terms (w_e = 0) of m points z: loss, thrust, L_t, L_k (each (m,)). 1, 0 for the
 * Python path (the batch bound), -1 with an exception set (the model's error, no memory). */
static int run_terms(run_t *r, const double *z, Py_ssize_t m, double *loss, double *thr, double *lt, double *lk) {
  double keys[RUN_BATCH][4], pos[RUN_BATCH][4], sign[RUN_BATCH], tv[RUN_BATCH];
  Py_ssize_t slot[RUN_BATCH], first[RUN_BATCH], n_new = 0; /* slot: cache entry, or -2 - (new point) */
  if (m > RUN_BATCH) return 0;
  for (Py_ssize_t i = 0; i < m; i++) {
    run_key(z + 4 * i, keys[i]);
    slot[i] = run_find(r, keys[i]);
    if (slot[i] >= 0) continue;
    for (Py_ssize_t j = 0; j < n_new && slot[i] < 0; j++) { /* new in this call already: its first row */
      const double *q = keys[first[j]];
      if (q[0] == keys[i][0] && q[1] == keys[i][1] && q[2] == keys[i][2] && q[3] == keys[i][3]) slot[i] = -2 - j;
    }
    if (slot[i] <= -2) continue;
    for (int a = 0; a < 4; a++) pos[n_new][a] = z[4 * i + a] * r->steps[a];
    sign[n_new] = pos[n_new][1] < 0 ? -1.0 : 1.0;
    pos[n_new][1] = fabs(pos[n_new][1]);
    first[n_new] = i;
    slot[i] = -2 - n_new++;
  }
  if (n_new) {
    if (!run_reserve(r, r->n + n_new)) return -1;
    int made = direct_api->thrust(r->direct, &pos[0][0], n_new, tv, r->gbuf, r->tbuf);
    if (made < 0) return -1;
    r->n_calls += made;
    r->n_evals += n_new;
    for (Py_ssize_t j = 0; j < n_new; j++) {
      memcpy(r->k[r->n + j], keys[first[j]], sizeof keys[0]);
      r->t[r->n + j] = sign[j] * tv[j];
    }
    for (Py_ssize_t i = 0; i < m; i++)
      if (slot[i] <= -2) slot[i] = r->n + (-2 - slot[i]);
    r->n += n_new;
  }
  for (Py_ssize_t i = 0; i < m; i++) {
    const double ti = r->t[slot[i]];
    const double *zi = z + 4 * i;
    thr[i] = ti;
    lt[i] = fabs(r->target - ti);
    double d0 = zi[0] - r->zc[0], d1 = zi[1] - r->zc[1], d2 = zi[2] - r->zc[2], d3 = zi[3] - r->zc[3];
    double sq = d0 * d0 + d1 * d1;
    sq = sq + d2 * d2;
    sq = sq + d3 * d3;
    lk[i] = sqrt(sq);
    loss[i] = r->w_t * lt[i] + r->w_k * lk[i];
  }
  return 1;
}

static PyObject *run(PyObject *self, PyObject *args) {
  Py_buffer vb, cb, ownb, zmb, tmb, zcb, gb, tbb;
  double target, w_t, w_k, tol;
  long long keep, max_iter, max_evals; /* Python ints (the caller clamps them to 2**62) */
  PyObject *spec, *memo, *err, *trim, *bounds;
  Py_ssize_t memo_size;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*dddLLdLw*w*OOOOnO", &vb, &cb, &ownb, &zmb, &tmb, &zcb, &target, &w_t,
                        &w_k, &keep, &max_iter, &tol, &max_evals, &gb, &tbb, &spec, &memo, &err, &trim, &memo_size,
                        &bounds))
    return NULL;
  PyObject *ret = NULL;
  run_t *r = NULL;
  void *handle = NULL;
  int have_direct = 0;
  double *work = NULL;
  if (!direct_api) {
    direct_api = (const direct_api_t *)PyCapsule_Import("finsim.controllers.inverse._pattern._DIRECT_API", 0);
    if (!direct_api) goto done;
    if (direct_api->version != 1) {
      direct_api = NULL;
      PyErr_SetString(PyExc_ValueError, "map run: the _pattern direct API has another version");
      goto done;
    }
  }
  {
    grid_t gr;
    domain_t d;
    const double *scales;
    Py_ssize_t n_s;
    if (!ctx_from(&vb, &cb, &gr, &d, &scales, &n_s)) goto done;
    const Py_ssize_t n_own = ownb.len / 32, s = tmb.len / 8, n = n_own + s;
    if (ownb.len % 32 || n_own < 1 || zmb.len != 32 * s || zcb.len != 32 || keep < 1 || max_iter < 1 ||
        gb.len < 4 * tbb.len || tbb.len < 8 * RUN_BATCH || 2 * n > RUN_BATCH || keep > RUN_BATCH ||
        (1 + n_s) * keep > RUN_BATCH) {
      if (ownb.len % 32 || n_own < 1 || zmb.len != 32 * s || zcb.len != 32 || keep < 1 || max_iter < 1 ||
          gb.len < 4 * tbb.len || tbb.len < 8 * RUN_BATCH) {
        PyErr_SetString(PyExc_ValueError, "map run: bad buffer sizes or counts");
        goto done;
      }
      ret = Py_NewRef(Py_None); /* batches beyond the bound: the Python path */
      goto done;
    }
    const double *own = (const double *)ownb.buf, *zm = (const double *)zmb.buf, *tm = (const double *)tmb.buf;
    for (Py_ssize_t i = 0; i < s; i++)
      if (!isfinite(tm[i])) {
        ret = Py_NewRef(Py_None);
        goto done;
      }
    r = (run_t *)calloc(1, sizeof(run_t));
    if (r) {
      r->cap = RUN_CACHE;
      r->k = (double(*)[4])malloc(sizeof(double) * 4 * RUN_CACHE);
      r->t = (double *)malloc(sizeof(double) * RUN_CACHE);
    }
    handle = malloc(direct_api->size);
    /* pts (2 n, 4) and their loss, thrust, L_t, L_k; the candidates (RUN_BATCH, 4) and theirs */
    work = (double *)malloc(sizeof(double) * (size_t)(16 * n + 8 * RUN_BATCH));
    if (!r || !r->k || !r->t || !handle || !work) {
      PyErr_NoMemory();
      goto done;
    }
    if (!direct_api->init(handle, spec, memo, err, trim, memo_size, bounds)) goto done;
    have_direct = 1;
    r->n = 0;
    r->n_evals = r->n_calls = 0;
    r->zc = (const double *)zcb.buf;
    r->steps = d.steps;
    r->target = target;
    r->w_t = w_t;
    r->w_k = w_k;
    r->direct = handle;
    r->gbuf = (double *)gb.buf;
    r->tbuf = (double *)tbb.buf;
    double *pts = work, *loss = pts + 8 * n, *thr = loss + 2 * n, *lt = thr + 2 * n, *lk = lt + 2 * n;
    double *cand = lk + 2 * n, *cl = cand + 4 * RUN_BATCH, *ct = cl + RUN_BATCH, *clt = ct + RUN_BATCH,
           *clk = clt + RUN_BATCH;
    /* Objective.seed: the map starts' own thrusts (setdefault: the first of equal keys) */
    if (!run_reserve(r, s)) goto done;
    for (Py_ssize_t i = 0; i < s; i++) {
      double k[4];
      run_key(zm + 4 * i, k);
      if (run_find(r, k) < 0) {
        memcpy(r->k[r->n], k, sizeof k);
        r->t[r->n++] = tm[i];
      }
    }
    /* call 1: the starts (own rows, then the map's) and the first Newton step of each */
    for (Py_ssize_t q = 0; q < n; q++) {
      const double *z = q < n_own ? own + 4 * q : zm + 4 * (q - n_own);
      double t, g[4];
      for (int a = 0; a < 4; a++) pts[4 * q + a] = z[a];
      if (!interp_row(&gr, z, &t, g) || !newton_row(z, q < n_own ? t : tm[q - n_own], g, r->zc, target, &d,
                                                     pts + 4 * (n + q))) {
        ret = Py_NewRef(Py_None);
        goto done;
      }
    }
    int st = run_terms(r, pts, 2 * n, loss, thr, lt, lk);
    if (st <= 0) {
      if (st == 0) ret = Py_NewRef(Py_None);
      goto done;
    }
    Py_ssize_t jb = 0; /* np.argmin: the first least loss */
    for (Py_ssize_t q = 1; q < 2 * n; q++)
      if (loss[q] < loss[jb]) jb = q;
    double best_z[4], best_f = loss[jb];
    memcpy(best_z, pts + 4 * jb, sizeof best_z);
    /* np.argsort(loss[n:], kind="stable")[:keep]: the keep least, ties in index order */
    Py_ssize_t order[RUN_BATCH], k_live = 0;
    for (Py_ssize_t q = 0; q < n; q++) {
      Py_ssize_t at = k_live < keep ? k_live++ : k_live; /* insertion into the sorted prefix */
      if (at == keep && !(loss[n + q] < loss[n + order[keep - 1]])) continue;
      if (at == keep) at = keep - 1;
      while (at > 0 && loss[n + q] < loss[n + order[at - 1]]) {
        order[at] = order[at - 1];
        at--;
      }
      order[at] = q;
    }
    double pz[4 * RUN_BATCH], ptv[RUN_BATCH], cz[4 * RUN_BATCH], ctv[RUN_BATCH];
    for (Py_ssize_t q = 0; q < k_live; q++) {
      memcpy(pz + 4 * q, pts + 4 * order[q], 4 * sizeof(double));
      ptv[q] = thr[order[q]];
      memcpy(cz + 4 * q, pts + 4 * (n + order[q]), 4 * sizeof(double));
      ctv[q] = thr[n + order[q]];
    }
    long long n_iter = 1;
    while (n_iter < max_iter && k_live > 0 && !(r->n_evals >= max_evals)) {
      /* ThrustMapSearcher._refine (the statements of refine() above) */
      Py_ssize_t kl = 0;
      double lz[4 * RUN_BATCH], ltv[RUN_BATCH];
      int live[RUN_BATCH];
      for (Py_ssize_t q = 0; q < k_live; q++) {
        live[q] = live_row(cz + 4 * q, pz + 4 * q, ctv[q], target, tol);
        if (live[q]) {
          memcpy(lz + 4 * kl, cz + 4 * q, 4 * sizeof(double));
          ltv[kl++] = ctv[q];
        }
      }
      if (kl == 0) break;
      for (Py_ssize_t qq = 0, q = 0; q < k_live; q++) {
        if (!live[q]) continue;
        if (refine_row(&gr, &d, scales, n_s, cz + 4 * q, pz + 4 * q, ctv[q], ptv[q], r->zc, target, cand, kl,
                       qq) <= 0) {  /* a node out of range or a point not finite: the Python path */
          ret = Py_NewRef(Py_None);
          goto done;
        }
        qq++;
      }
      const Py_ssize_t mc = (1 + n_s) * kl;
      st = run_terms(r, cand, mc, cl, ct, clt, clk);
      if (st <= 0) {
        if (st == 0) ret = Py_NewRef(Py_None);
        goto done;
      }
      n_iter++;
      Py_ssize_t kb = 0;
      for (Py_ssize_t q = 1; q < mc; q++)
        if (cl[q] < cl[kb]) kb = q;
      if (cl[kb] < best_f) {
        best_f = cl[kb];
        memcpy(best_z, cand + 4 * kb, sizeof best_z);
      }
      memcpy(pz, lz, sizeof(double) * 4 * (size_t)kl);
      memcpy(ptv, ltv, sizeof(double) * (size_t)kl);
      memcpy(cz, cand, sizeof(double) * 4 * (size_t)kl);
      memcpy(ctv, ct, sizeof(double) * (size_t)kl);
      k_live = kl;
    }
    /* the answer's and the start's terms (Searcher.search, Objective.result: from the cache) */
    double bl, bt, blt, blk, sl, stv, slt, slk;
    if (run_terms(r, best_z, 1, &bl, &bt, &blt, &blk) <= 0 || run_terms(r, own, 1, &sl, &stv, &slt, &slk) <= 0) {
      if (!PyErr_Occurred()) ret = Py_NewRef(Py_None);
      goto done;
    }
    ret = Py_BuildValue("(ddddddddddddLLL)", best_z[0], best_z[1], best_z[2], best_z[3], bl, bt, blt, blk, sl, stv,
                        slt, slk, n_iter, r->n_evals, r->n_calls);
  }
done:
  if (have_direct) direct_api->release(handle);
  free(handle);
  if (r) {
    free(r->k);
    free(r->t);
  }
  free(r);
  free(work);
  PyBuffer_Release(&vb); PyBuffer_Release(&cb); PyBuffer_Release(&ownb); PyBuffer_Release(&zmb);
  PyBuffer_Release(&tmb); PyBuffer_Release(&zcb); PyBuffer_Release(&gb); PyBuffer_Release(&tbb);
  return ret;
}

static PyMethodDef methods[] = {
    {"choose", choose, METH_VARARGS, "The map searcher's warm-start indices in one pass (see the file's header)."},
    {"interpolate", interpolate, METH_VARARGS, "ThrustMap.interpolate's statements per point."},
    {"newton", newton, METH_VARARGS, "ThrustMapSearcher.newton_steps' statements per point."},
    {"scaled", scaled, METH_VARARGS, "The projected scaled Newton steps of a refinement call."},
    {"start_points", start_points, METH_VARARGS, "The first forward call's points of ThrustMapSearcher._run."},
    {"refine", refine, METH_VARARGS, "One refinement step of ThrustMapSearcher._run (its live starts' candidates)."},
    {"run", run, METH_VARARGS, "ThrustMapSearcher's search after the warm starts, in one call (see its comment)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_map_starts",
                                    "The map searcher's warm starts in one pass (optional C kernel).", -1, methods};

PyMODINIT_FUNC PyInit__map_starts(void) { return PyModule_Create(&module); }
