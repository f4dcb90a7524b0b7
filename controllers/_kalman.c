/* One flapping cycle of position samples through the Kalman filter (optional C extension).
 *
 * Step of the data flow: sensors -> **estimator** (controllers/estimation.py,
 * PositionKalman.update_samples_with_thrust). Per sample k, with the state x = (x0, x1)
 * (m, m/s), the covariance P (2 x 2) and the filter time t, the statements of the Python
 * path (filterpy's predict and update written out, estimation.py), in the same float64
 * order, compiled without fast-math or FP contraction:
 *
 *   u  = (T - (c1 x1 + (c2 x1) |x1|)) / m          the estimator's input, m/s^2
 *   dt = t_k - t;  if dt > 0:
 *     x = ((x0 + dt x1) + ((0.5 dt) dt) u, x1 + dt u)
 *     P = F P F' + Q,  Q = q (dt^3 / 3, dt^2 / 2; dt^2 / 2, dt)   (dt^n: libm pow, as Python's **)
 *   update with z_k (H = [1, 0], R = r), Joseph form, as PositionKalman._update
 *   t = t_k
 *
 * F P F' is numpy's np.dot(np.dot(F, P), F.T) as OpenBLAS computes a 2 x 2 product: per
 * entry a0 b0, then fma(a1, b1, .). That is the one place where the bits depend on the
 * BLAS, so the Python side checks this kernel against numpy on first use and does not
 * use it where they differ (PositionKalman._kernel_agrees).
 *
 * cycle(state, times, positions, k, r, q, thrust, mass, c1, c2, gains)
 *   state float64 (7,): x0, x1, P00, P01, P10, P11, t (in and out);
 *   gains float64 (4,) out: the last update's K0, K1, innovation y and its variance S.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static PyObject *cycle(PyObject *self, PyObject *args) {
  Py_buffer sb, tb, zb, gb;
  Py_ssize_t k;
  double r, q, thrust, mass, c1, c2;
  if (!PyArg_ParseTuple(args, "w*y*y*nddddddw*", &sb, &tb, &zb, &k, &r, &q, &thrust, &mass, &c1, &c2, &gb))
    return NULL;
  PyObject *ret = NULL;
  if (sb.len < 7 * (Py_ssize_t)sizeof(double) || gb.len < 4 * (Py_ssize_t)sizeof(double) || k < 0 ||
      tb.len < k * (Py_ssize_t)sizeof(double) || zb.len < k * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "cycle: bad buffer sizes");
    goto done;
  }
  {
    double *s = (double *)sb.buf, *g = (double *)gb.buf;
    const double *ts = (const double *)tb.buf, *zs = (const double *)zb.buf;
    double x0 = s[0], x1 = s[1], p00 = s[2], p01 = s[3], p10 = s[4], p11 = s[5], t = s[6];
    for (Py_ssize_t i = 0; i < k; i++) {
      double u = (thrust - (c1 * x1 + c2 * x1 * fabs(x1))) / mass;
      double dt = ts[i] - t;
      if (dt > 0) {
        double b0 = 0.5 * dt * dt;
        x0 = (x0 + dt * x1) + b0 * u;
        x1 = x1 + dt * u;
        double fp00 = fma(dt, p10, p00), fp01 = fma(dt, p11, p01), fp10 = p10, fp11 = p11;
        double m00 = fma(fp01, dt, fp00), m01 = fp01, m10 = fma(fp11, dt, fp10), m11 = fp11;
        double q00 = q * (pow(dt, 3.0) / 3.0), q01 = q * (pow(dt, 2.0) / 2.0), q11 = q * dt;
        p00 = m00 + q00;
        p01 = m01 + q01;
        p10 = m10 + q01;
        p11 = m11 + q11;
      }
      double y = zs[i] - x0;
      double S = p00 + r;
      double inv_s = 1.0 / S;
      double k0 = p00 * inv_s, k1 = p10 * inv_s;
      x0 = x0 + k0 * y;
      x1 = x1 + k1 * y;
      double a = 1.0 - k0, b = -k1;
      double a00 = a * p00, a01 = a * p01;
      double a10 = b * p00 + p10, a11 = b * p01 + p11;
      double kr0 = k0 * r, kr1 = k1 * r;
      p00 = a00 * a + kr0 * k0;
      p01 = (a00 * b + a01) + kr0 * k1;
      p10 = a10 * a + kr1 * k0;
      p11 = (a10 * b + a11) + kr1 * k1;
      g[0] = k0;
      g[1] = k1;
      g[2] = y;
      g[3] = S;
      t = ts[i];
    }
    s[0] = x0; s[1] = x1; s[2] = p00; s[3] = p01; s[4] = p10; s[5] = p11; s[6] = t;
    Py_INCREF(Py_None);
    ret = Py_None;
  }
done:
  PyBuffer_Release(&sb);
  PyBuffer_Release(&tb);
  PyBuffer_Release(&zb);
  PyBuffer_Release(&gb);
  return ret;
}

static PyMethodDef methods[] = {
    {"cycle", cycle, METH_VARARGS, "A cycle of position samples through the Kalman filter (see the file)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kalman",
                                    "The position Kalman filter's per-cycle loop in C (optional).", -1, methods};

PyMODINIT_FUNC PyInit__kalman(void) { return PyModule_Create(&module); }
