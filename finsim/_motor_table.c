/* The motor table's phase interpolation without numpy temporaries (optional C extension).
 *
 * Step of the data flow: gait -> **motor histories** (finsim/motor.py, _interp). For each
 * gait r (its table cell i0[r], j0[r], weights wa[r], wf[r] and sign[r], computed by the
 * caller) and each phase sample s, the statements of _interp's numpy path, in the same
 * float64 order (compiled without fast-math or FP contraction, so the values are
 * bit-identical; tests/test_motor.py compares both paths):
 *
 *   q  = phase[r, s] mod 1            (numpy's float remainder: the sign of the divisor)
 *   p  = q * P;  k0 = int(p) % P;  k1 = (k0 + 1) % P;  wp = p - floor(p);  wq = 1 - wp
 *   c(i, j) = t[i, j, k0] * wq + t[i, j, k1] * wp
 *   out[r, s] = sign[r] * ((1 - wa) * ((1 - wf) * c(i0, j0) + wf * c(i0, j0 + 1))
 *                          + wa * ((1 - wf) * c(i0 + 1, j0) + wf * c(i0 + 1, j0 + 1)))
 *
 * interp(t, n_freqs, n_phases, i0, j0, wa, wf, sign, phase, m, out)
 *   t float64 (amps, freqs, P) C-contiguous; i0, j0 int64 (n,); wa, wf, sign float64 (n,);
 *   phase float64 (n, m) C-contiguous; out float64 (n, m).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

static PyObject *interp(PyObject *self, PyObject *args) {
  Py_buffer tb, ib, jb, ab, fb, sb, pb, ob;
  Py_ssize_t n_f, n_p, m;
  if (!PyArg_ParseTuple(args, "y*nny*y*y*y*y*y*nw*", &tb, &n_f, &n_p, &ib, &jb, &ab, &fb, &sb, &pb, &m, &ob))
    return NULL;
  PyObject *ret = NULL;
  Py_ssize_t n = ib.len / (Py_ssize_t)sizeof(int64_t);
  Py_ssize_t n_t = tb.len / (Py_ssize_t)sizeof(double);
  if (n_f < 2 || n_p < 1 || m < 0 || jb.len != ib.len || ab.len < n * (Py_ssize_t)sizeof(double) ||
      fb.len < n * (Py_ssize_t)sizeof(double) || sb.len < n * (Py_ssize_t)sizeof(double) ||
      pb.len < n * m * (Py_ssize_t)sizeof(double) || ob.len < n * m * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "interp: bad buffer sizes");
    goto done;
  }
  {
    const double *t = (const double *)tb.buf, *wa_ = (const double *)ab.buf, *wf_ = (const double *)fb.buf;
    const double *sg = (const double *)sb.buf, *ph = (const double *)pb.buf;
    const int64_t *i0_ = (const int64_t *)ib.buf, *j0_ = (const int64_t *)jb.buf;
    double *out = (double *)ob.buf;
    const double P = (double)n_p;
    for (Py_ssize_t r = 0; r < n; r++) {
      const double wa = wa_[r], wf = wf_[r], s = sg[r];
      Py_ssize_t r00 = (i0_[r] * n_f + j0_[r]) * n_p, r01 = r00 + n_p;
      Py_ssize_t r10 = r00 + n_f * n_p, r11 = r10 + n_p;
      if (r00 < 0 || r11 + n_p > n_t) {
        PyErr_SetString(PyExc_ValueError, "interp: table cell out of range");
        goto done;
      }
      for (Py_ssize_t k = 0; k < m; k++) {
        double a = ph[r * m + k];
        double q = fmod(a, 1.0);
        if (q != 0.0) {
          if (q < 0.0) q += 1.0;
        } else {
          q = 0.0;  /* copysign(0, 1) */
        }
        double p = q * P;
        Py_ssize_t k0 = ((Py_ssize_t)p) % n_p;
        Py_ssize_t k1 = (k0 + 1) % n_p;
        double wp = p - floor(p);
        double wq = 1.0 - wp;
        double c00 = t[r00 + k0] * wq + t[r00 + k1] * wp;
        double c01 = t[r01 + k0] * wq + t[r01 + k1] * wp;
        double c10 = t[r10 + k0] * wq + t[r10 + k1] * wp;
        double c11 = t[r11 + k0] * wq + t[r11 + k1] * wp;
        double val = (1.0 - wa) * ((1.0 - wf) * c00 + wf * c01) + wa * ((1.0 - wf) * c10 + wf * c11);
        out[r * m + k] = s * val;
      }
    }
    Py_INCREF(Py_None);
    ret = Py_None;
  }
done:
  PyBuffer_Release(&tb);
  PyBuffer_Release(&ib);
  PyBuffer_Release(&jb);
  PyBuffer_Release(&ab);
  PyBuffer_Release(&fb);
  PyBuffer_Release(&sb);
  PyBuffer_Release(&pb);
  PyBuffer_Release(&ob);
  return ret;
}

static PyMethodDef methods[] = {
    {"interp", interp, METH_VARARGS, "The motor table's phase interpolation (see the file)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_motor_table",
                                    "The motor table's phase interpolation in C (optional).", -1, methods};

PyMODINIT_FUNC PyInit__motor_table(void) { return PyModule_Create(&module); }
