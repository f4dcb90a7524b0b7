/* One flapping cycle of MuJoCo steps without Python per step (optional C extension).
 *
 * Step of the data flow: thrust -> **vehicle**. finsim/plant/mujoco_vehicle.py calls these
 * loops where it would otherwise run the same statements once per physics step in Python;
 * the arithmetic is the same, statement for statement, so the float sequence is identical
 * (tests/test_plant_cycle_kernel.py compares both paths bit for bit):
 *
 *   run_cycle:  per step k: ctrl[0:nu] = table[k]; v = qvel[iv]; qfrc[iv] = -c2 * v * |v|;
 *               (wrench) xfrc[hull] = wrench[k]; mj_step; pos[k] = qpos[iq];
 *               (record) fin[k] = qpos[fq0:fq0+4]
 *   run_record: per step k: ctrl[0:nu] = table[k]; q[k] = qpos[fq0:+4]; qd[k] = qvel[fv0:+4]; mj_step
 *
 * The kernel does not link libmujoco: the caller passes mj_step's address (from the
 * libmujoco the bindings loaded) and the raw mjModel / mjData pointers and the addresses of
 * mjData's ctrl, qpos, qvel, qfrc_applied and xfrc_applied arrays (fixed for the life of an
 * mjData). Everything is float64. Compiled without fast-math or FP contraction.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

typedef void (*mj_step_fn)(const void *m, void *d);

static PyObject *run_cycle(PyObject *self, PyObject *args) {
  unsigned long long step_a, m_a, d_a, ctrl_a, qpos_a, qvel_a, qfrc_a, xfrc_a;
  Py_buffer table, wrench, pos, fin;
  Py_ssize_t n, nu, iv, iq, hull, fq0;
  double c2;
  int has_wrench, record;
  if (!PyArg_ParseTuple(args, "KKKKKKKKy*y*w*w*nnnnndnpp", &step_a, &m_a, &d_a, &ctrl_a, &qpos_a,
                        &qvel_a, &qfrc_a, &xfrc_a, &table, &wrench, &pos, &fin, &n, &nu, &iv, &iq,
                        &hull, &c2, &fq0, &has_wrench, &record))
    return NULL;
  PyObject *ret = NULL;
  if (table.len < (Py_ssize_t)(n * nu * sizeof(double)) || pos.len < (Py_ssize_t)(n * sizeof(double)) ||
      (has_wrench && wrench.len < (Py_ssize_t)(n * 6 * sizeof(double))) ||
      (record && fin.len < (Py_ssize_t)(n * 4 * sizeof(double)))) {
    PyErr_SetString(PyExc_ValueError, "run_cycle: a buffer is shorter than n steps");
    goto done;
  }
  {
    mj_step_fn step = (mj_step_fn)(uintptr_t)step_a;
    const void *m = (const void *)(uintptr_t)m_a;
    void *d = (void *)(uintptr_t)d_a;
    double *ctrl = (double *)(uintptr_t)ctrl_a, *qpos = (double *)(uintptr_t)qpos_a;
    double *qvel = (double *)(uintptr_t)qvel_a, *qfrc = (double *)(uintptr_t)qfrc_a;
    double *xfrc = (double *)(uintptr_t)xfrc_a;
    const double *tab = (const double *)table.buf, *wr = (const double *)wrench.buf;
    double *p = (double *)pos.buf, *f = (double *)fin.buf;
    for (Py_ssize_t k = 0; k < n; k++) {
      memcpy(ctrl, tab + k * nu, (size_t)nu * sizeof(double));
      double v = qvel[iv];
      qfrc[iv] = -c2 * v * fabs(v);
      if (has_wrench) memcpy(xfrc + hull * 6, wr + k * 6, 6 * sizeof(double));
      step(m, d);
      p[k] = qpos[iq];
      if (record) memcpy(f + k * 4, qpos + fq0, 4 * sizeof(double));
    }
  }
  ret = Py_None;
  Py_INCREF(ret);
done:
  PyBuffer_Release(&table);
  PyBuffer_Release(&wrench);
  PyBuffer_Release(&pos);
  PyBuffer_Release(&fin);
  return ret;
}

static PyObject *run_record(PyObject *self, PyObject *args) {
  unsigned long long step_a, m_a, d_a, ctrl_a, qpos_a, qvel_a;
  Py_buffer table, q, qd;
  Py_ssize_t n, nu, fq0, fv0;
  if (!PyArg_ParseTuple(args, "KKKKKKy*w*w*nnnn", &step_a, &m_a, &d_a, &ctrl_a, &qpos_a, &qvel_a,
                        &table, &q, &qd, &n, &nu, &fq0, &fv0))
    return NULL;
  PyObject *ret = NULL;
  if (table.len < (Py_ssize_t)(n * nu * sizeof(double)) || q.len < (Py_ssize_t)(n * 4 * sizeof(double)) ||
      qd.len < (Py_ssize_t)(n * 4 * sizeof(double))) {
    PyErr_SetString(PyExc_ValueError, "run_record: a buffer is shorter than n steps");
    goto done;
  }
  {
    mj_step_fn step = (mj_step_fn)(uintptr_t)step_a;
    const void *m = (const void *)(uintptr_t)m_a;
    void *d = (void *)(uintptr_t)d_a;
    double *ctrl = (double *)(uintptr_t)ctrl_a, *qpos = (double *)(uintptr_t)qpos_a;
    double *qvel = (double *)(uintptr_t)qvel_a;
    const double *tab = (const double *)table.buf;
    double *qo = (double *)q.buf, *qdo = (double *)qd.buf;
    for (Py_ssize_t k = 0; k < n; k++) {
      memcpy(ctrl, tab + k * nu, (size_t)nu * sizeof(double));
      memcpy(qo + k * 4, qpos + fq0, 4 * sizeof(double));
      memcpy(qdo + k * 4, qvel + fv0, 4 * sizeof(double));
      step(m, d);
    }
  }
  ret = Py_None;
  Py_INCREF(ret);
done:
  PyBuffer_Release(&table);
  PyBuffer_Release(&q);
  PyBuffer_Release(&qd);
  return ret;
}

static PyMethodDef methods[] = {
    {"run_cycle", run_cycle, METH_VARARGS, "One cycle of steps with the per-step hull drag (see the file)."},
    {"run_record", run_record, METH_VARARGS, "One cycle of steps recording the fins' angles and rates."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cycle",
                                    "MuJoCo cycle loops without Python per step.", -1, methods};

PyMODINIT_FUNC PyInit__cycle(void) { return PyModule_Create(&module); }
