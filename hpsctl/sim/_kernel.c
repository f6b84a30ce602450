/* The simulated board's per-step work in C: the roll plant's RK4 step with its fin model and the surge, the IMU's
 * reading with its noise and its bytes in an IMU frame, and the firmware's read of an unsigned COMMAND
 * (hpsctl/sim/kernel.py loads it; docs/benchmarks.md, "The simulator's kernel").
 *
 * Each function is the same arithmetic, in the same order, as the Python it stands in for (RollPlant's
 * integrator in plant.py, ImuSensor.read in sensor.py, random.Random's gauss for the noise), so both give the
 * same bits and tests/sim/test_kernel.py holds them to it: IEEE doubles without contraction (setup.py passes
 * -ffp-contract=off), the C library's sin, cos, atan2, log, pow and sqrt, which are the ones Python's math module
 * calls, and Python's MT19937 carried over from the sensor's random.Random.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#define API 5 /* kernel.py refuses a build of another version (an old .so beside edited sources) */

/* ---- the roll plant ---------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    /* the three strips of a fin (core/fin_lift.py's span_strips): radius, 1/2 rho c dr */
    double r[3], w[3];
    double rudders, slope, stall, peak, floor_, drop, cd0, cd90;
    /* still water (FinSection.oscillating_drag): C_D = kc_scale KC^(-1/3) at most kc_max (0: off), each strip's
     * KC per rad of amplitude, omega_n^2 */
    double kc_scale, kc_max, kc[3], wn2;
    /* the circulatory lift's lag (core/fin_lift.py's wagner_lags): 1 - A1 - A2, A1, b1 2/c, A2, b2 2/c */
    double steady_share, share1, rate1, share2, rate2;
    double damping, damping_quad, restoring, inertia;
    /* the surge (core/surge.py): efficiency, the static thrust's (2 rho A_disk)^(1/3), 1/2 rho C_D A, m_eff */
    double efficiency, static_factor, drag_factor, surge_mass;
} RollKernel;

/* math.atan2's own special cases (Modules/mathmodule.c, m_atan2), then the C library's */
static double py_atan2(double y, double x) {
    if (isnan(x) || isnan(y)) return NAN;
    if (isinf(y)) {
        if (isinf(x)) return copysign(copysign(1.0, x) == 1.0 ? 0.25 * M_PI : 0.75 * M_PI, y);
        return copysign(0.5 * M_PI, y);
    }
    if (isinf(x) || y == 0.0) return copysign(1.0, x) == 1.0 ? copysign(0.0, y) : copysign(M_PI, y);
    return atan2(y, x);
}

/* FinSection.lift past the stall, for a >= stall */
static double post_stall(const RollKernel *k, double a) {
    double s = k->stall;
    if (a <= s + k->drop) return k->peak * (1.0 - (1.0 - k->floor_) * (a - s) / k->drop);
    double end = s + k->drop;
    return k->peak * k->floor_ * sin(2.0 * a) / sin(2.0 * end);
}

/* C_L with alpha's sign: plant.py's inlined form below the stall, FinSection.lift above it */
static double lift(const RollKernel *k, double alpha) {
    if (alpha >= 0.0) return alpha <= k->stall ? k->slope * alpha : post_stall(k, alpha);
    return -alpha <= k->stall ? -(k->slope * -alpha) : -post_stall(k, -alpha);
}

/* RollPlant._accel_function's accel: the roll acceleration and the lift lag states' derivatives into out */
static void accel(const RollKernel *k, double roll, double rate, double m_ext, double port, double stbd,
                  double speed, double y1, double y2, double *out) {
    double lift_m = 0.0, drag_m = 0.0;
    double amplitude = sqrt(roll * roll + rate * rate / k->wn2);
    for (int i = 0; i < 3; i++) {
        double r = k->r[i];
        double cd90 = k->cd90;
        if (k->kc_max > 0.0) {
            double root = pow(k->kc[i] * amplitude, 1.0 / 3.0);
            double c_kc = k->kc_scale >= k->kc_max * root ? k->kc_max : k->kc_scale / root;
            double across = k->wn2 * (r * amplitude) * (r * amplitude);
            if (c_kc > k->cd90 && across > 0.0) cd90 = k->cd90 + across / (across + speed * speed) * (c_kc - k->cd90);
        }
        double sideways = rate * r;
        double gamma = py_atan2(sideways, speed);
        double q_r = k->w[i] * (speed * speed + sideways * sideways) * r;
        double cos_g = cos(gamma), sin_g = sin(gamma);
        double a_port = port - gamma, a_stbd = -stbd - gamma;
        double lift_sum = lift(k, a_port) + lift(k, a_stbd);
        double sp = sin(a_port), ss = sin(a_stbd);
        double drag = (k->cd0 + cd90 * sp * sp) + (k->cd0 + cd90 * ss * ss);
        if (k->rudders != 0.0) {
            lift_sum += k->rudders * lift(k, -gamma);
            drag += k->rudders * (k->cd0 + cd90 * sin_g * sin_g);
        }
        lift_m += q_r * lift_sum * cos_g;
        drag_m += q_r * drag * sin_g;
    }
    double side = rate * k->r[1];
    double flow = sqrt(speed * speed + side * side);
    double m_fins = (k->steady_share * lift_m + k->share1 * y1 + k->share2 * y2) - drag_m;
    out[0] = (m_fins + m_ext - k->damping * rate - k->damping_quad * rate * fabs(rate) - k->restoring * sin(roll))
             / k->inertia;
    out[1] = k->rate1 * flow * (lift_m - y1);
    out[2] = k->rate2 * flow * (lift_m - y2);
}

static int doubles(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, double *out, const char *name) {
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", name, want, nargs);
        return -1;
    }
    for (Py_ssize_t i = 0; i < nargs; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static int RollKernel_init(RollKernel *self, PyObject *args, PyObject *kwds) {
    static char *names[] = {"r0", "w0", "r1", "w1", "r2", "w2", "rudders", "slope", "stall", "peak", "floor",
                            "drop", "cd0", "cd90", "kc_scale", "kc_max", "kc0", "kc1", "kc2", "wn2", "steady_share", "share1", "rate1", "share2", "rate2", "damping",
                            "damping_quad", "restoring", "inertia", "efficiency", "static_factor", "drag_factor",
                            "surge_mass", NULL};
    return PyArg_ParseTupleAndKeywords(
               args, kwds, "$ddddddddddddddddddddddddddddddddd", names, &self->r[0], &self->w[0], &self->r[1],
               &self->w[1], &self->r[2], &self->w[2], &self->rudders, &self->slope, &self->stall, &self->peak,
               &self->floor_, &self->drop, &self->cd0, &self->cd90, &self->kc_scale, &self->kc_max, &self->kc[0],
               &self->kc[1], &self->kc[2], &self->wn2, &self->steady_share, &self->share1,
               &self->rate1, &self->share2, &self->rate2, &self->damping, &self->damping_quad, &self->restoring,
               &self->inertia, &self->efficiency, &self->static_factor, &self->drag_factor, &self->surge_mass)
               ? 0
               : -1;
}

/* accel(roll, rate, m_ext, port, stbd, speed, y1, y2) -> (roll acceleration, y1', y2') */
static PyObject *RollKernel_accel(RollKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[8], out[3];
    if (doubles(args, nargs, 8, a, "accel") < 0) return NULL;
    accel(self, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], out);
    return Py_BuildValue("(ddd)", out[0], out[1], out[2]);
}

static double clamp_move(double d, double low, double high) { return d < low ? low : d > high ? high : d; }

/* RollPlant._rk4_substeps's loop of n RK4 substeps of h, the servos slewing at max_move a substep: st = (port, stbd,
 * roll, rate, y1, y2) in, and after them */
static void substeps(const RollKernel *self, long n, double h, double max_move, double port_t, double stbd_t,
                     double m, double speed, double *st) {
    double port = st[0], stbd = st[1], x = st[2], v = st[3], y1 = st[4], y2 = st[5];
    double half_h = 0.5 * h, sixth_h = h / 6.0, low = -max_move, half_move = 0.5 * max_move;
    double k1[3], k2[3], k3[3], k4[3];
    for (long i = 0; i < n; i++) {
        double d = port_t - port;
        double port_mid = port + clamp_move(d, -half_move, half_move);
        double port_end = port + clamp_move(d, low, max_move);
        d = stbd_t - stbd;
        double stbd_mid = stbd + clamp_move(d, -half_move, half_move);
        double stbd_end = stbd + clamp_move(d, low, max_move);
        accel(self, x, v, m, port, stbd, speed, y1, y2, k1);
        double k2x = v + half_h * k1[0];
        accel(self, x + half_h * v, k2x, m, port_mid, stbd_mid, speed, y1 + half_h * k1[1], y2 + half_h * k1[2],
              k2);
        double k3x = v + half_h * k2[0];
        accel(self, x + half_h * k2x, k3x, m, port_mid, stbd_mid, speed, y1 + half_h * k2[1], y2 + half_h * k2[2],
              k3);
        double k4x = v + h * k3[0];
        accel(self, x + h * k3x, k4x, m, port_end, stbd_end, speed, y1 + h * k3[1], y2 + h * k3[2], k4);
        double x_next = x + sixth_h * (v + 2.0 * k2x + 2.0 * k3x + k4x);
        v = v + sixth_h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
        y1 = y1 + sixth_h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
        y2 = y2 + sixth_h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]);
        x = x_next;
        port = port_end;
        stbd = stbd_end;
    }
    st[0] = port;
    st[1] = stbd;
    st[2] = x;
    st[3] = v;
    st[4] = y1;
    st[5] = y2;
}

/* core/surge.py's surge_accel_m_s2, for a power > 0 where it reaches static_thrust_n */
static double surge_accel(const RollKernel *k, double power, double v) {
    double thrust = 0.0;
    if (power > 0.0) {
        double useful = k->efficiency * (0.0 > power ? 0.0 : power);
        double bound = pow(useful, 2.0 / 3.0) * k->static_factor;
        if (v <= 0.0) {
            thrust = bound;
        } else {
            double by_power = k->efficiency * power / v;
            thrust = bound < by_power ? bound : by_power;
        }
    }
    return (thrust - k->drag_factor * v * fabs(v)) / k->surge_mass;
}

/* core.surge.Surge.step: the midpoint rule, never below zero */
static double surge_next(const RollKernel *self, double dt, double power, double v) {
    double mid = v + 0.5 * dt * surge_accel(self, power, v);
    mid = mid > 0.0 ? mid : 0.0; /* Python's max(0.0, x): 0.0 unless x > 0.0 (a NaN too) */
    double next = v + dt * surge_accel(self, power, mid);
    return next > 0.0 ? next : 0.0;
}

/* advance(dt, max_substep, servo_rate, port_target, stbd_target, m_ext, power, speed, port, stbd, roll, rate, y1,
 * y2) -> (port, stbd, roll, rate, y1, y2, speed): RollPlant.step in one call, its roll split into RK4 substeps of
 * at most max_substep at the speed at the start, then the surge on `power` (a NaN: the speed held) */
static PyObject *RollKernel_advance(RollKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[14];
    if (doubles(args, nargs, 14, a, "advance") < 0) return NULL;
    double dt = a[0], power = a[6], speed = a[7];
    double q = ceil(dt / a[1] - 1e-9); /* _roll_step's max(1, math.ceil(dt / _MAX_STEP_S - 1e-9)) */
    if (!(q < 2147483647.0)) { /* math.ceil raises for a NaN or an infinity */
        PyErr_SetString(PyExc_ValueError, "a step of no finite length");
        return NULL;
    }
    long n = q < 1.0 ? 1 : (long)q;
    double h = dt / (double)n;
    substeps(self, n, h, a[2] * h, a[3], a[4], a[5], speed, a + 8);
    if (!isnan(power)) speed = surge_next(self, dt, power, speed);
    return Py_BuildValue("(ddddddd)", a[8], a[9], a[10], a[11], a[12], a[13], speed);
}

static PyMethodDef RollKernel_methods[] = {
    {"accel", (PyCFunction)(void (*)(void))RollKernel_accel, METH_FASTCALL, "roll_accel at a state"},
    {"advance", (PyCFunction)(void (*)(void))RollKernel_advance, METH_FASTCALL, "RollPlant.step: roll and surge"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject RollKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.sim._kernel.RollKernel",
    .tp_basicsize = sizeof(RollKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The roll plant's acceleration and RK4 step, with its parameters",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RollKernel_init,
    .tp_methods = RollKernel_methods,
};

/* ---- the IMU ----------------------------------------------------------------------------------- */

#define MT_N 624
#define MT_M 397

typedef struct {
    PyObject_HEAD
    double m[9];  /* vehicle to board, row-major */
    double lever[3], scale[3], offset[3], bias[3];
    double gyro_noise, accel_noise, gyro_lsb, accel_lsb;
    uint32_t mt[MT_N];
    int index;
    int has_next;
    double gauss_next;
} ImuKernel;

/* CPython's Modules/_randommodule.c, genrand_uint32 */
static uint32_t genrand_uint32(ImuKernel *self) {
    static const uint32_t mag01[2] = {0x0U, 0x9908b0dfU};
    uint32_t y, *mt = self->mt;
    if (self->index >= MT_N) {
        int kk;
        for (kk = 0; kk < MT_N - MT_M; kk++) {
            y = (mt[kk] & 0x80000000U) | (mt[kk + 1] & 0x7fffffffU);
            mt[kk] = mt[kk + MT_M] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        for (; kk < MT_N - 1; kk++) {
            y = (mt[kk] & 0x80000000U) | (mt[kk + 1] & 0x7fffffffU);
            mt[kk] = mt[kk + (MT_M - MT_N)] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        y = (mt[MT_N - 1] & 0x80000000U) | (mt[0] & 0x7fffffffU);
        mt[MT_N - 1] = mt[MT_M - 1] ^ (y >> 1) ^ mag01[y & 0x1U];
        self->index = 0;
    }
    y = mt[self->index++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

/* random.Random.random */
static double uniform(ImuKernel *self) {
    uint32_t a = genrand_uint32(self) >> 5, b = genrand_uint32(self) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

/* random.Random.gauss(0.0, 1.0): Box-Muller pairs, the second normal kept for the next call */
static double gauss(ImuKernel *self) {
    double z;
    if (self->has_next) {
        z = self->gauss_next;
        self->has_next = 0;
    } else {
        double x2pi = uniform(self) * (2.0 * M_PI);
        double g2rad = sqrt(-2.0 * log(1.0 - uniform(self)));
        z = cos(x2pi) * g2rad;
        self->gauss_next = sin(x2pi) * g2rad;
        self->has_next = 1;
    }
    return 0.0 + z * 1.0;
}

static int seq3(PyObject *seq, double *out, Py_ssize_t n, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "%s: %zd numbers expected", name, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

/* the generator's state as random.Random.getstate gives it: (3, (624 words, index), gauss_next) */
static int set_state(ImuKernel *self, PyObject *state) {
    PyObject *words, *next;
    int version;
    if (!PyArg_ParseTuple(state, "iO!O;a random.Random state", &version, &PyTuple_Type, &words, &next)) return -1;
    if (version != 3 || PyTuple_GET_SIZE(words) != MT_N + 1) {
        PyErr_SetString(PyExc_ValueError, "not a version 3 random.Random state");
        return -1;
    }
    for (int i = 0; i < MT_N; i++) {
        unsigned long w = PyLong_AsUnsignedLong(PyTuple_GET_ITEM(words, i));
        if (w == (unsigned long)-1 && PyErr_Occurred()) return -1;
        self->mt[i] = (uint32_t)w;
    }
    long index = PyLong_AsLong(PyTuple_GET_ITEM(words, MT_N));
    if (index == -1 && PyErr_Occurred()) return -1;
    if (index < 0 || index > MT_N) {
        PyErr_SetString(PyExc_ValueError, "a random.Random state's index out of range");
        return -1;
    }
    self->index = (int)index;
    self->has_next = next != Py_None;
    if (self->has_next) {
        self->gauss_next = PyFloat_AsDouble(next);
        if (self->gauss_next == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static int ImuKernel_init(ImuKernel *self, PyObject *args, PyObject *kwds) {
    static char *names[] = {"vehicle_to_board", "lever_arm_m", "scale", "offset", "bias", "gyro_noise",
                            "accel_noise", "gyro_lsb", "accel_lsb", "rng_state", NULL};
    PyObject *m, *lever, *scale, *offset, *bias, *state;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "$OOOOOddddO", names, &m, &lever, &scale, &offset, &bias,
                                     &self->gyro_noise, &self->accel_noise, &self->gyro_lsb, &self->accel_lsb,
                                     &state))
        return -1;
    if (seq3(m, self->m, 9, "vehicle_to_board") < 0 || seq3(lever, self->lever, 3, "lever_arm_m") < 0
        || seq3(scale, self->scale, 3, "scale") < 0 || seq3(offset, self->offset, 3, "offset") < 0
        || seq3(bias, self->bias, 3, "bias") < 0)
        return -1;
    return set_state(self, state);
}

static PyObject *ImuKernel_getstate(ImuKernel *self, PyObject *Py_UNUSED(ignored)) {
    PyObject *words = PyTuple_New(MT_N + 1);
    if (words == NULL) return NULL;
    for (int i = 0; i < MT_N; i++) {
        PyObject *w = PyLong_FromUnsignedLong(self->mt[i]);
        if (w == NULL) {
            Py_DECREF(words);
            return NULL;
        }
        PyTuple_SET_ITEM(words, i, w);
    }
    PyObject *index = PyLong_FromLong(self->index);
    if (index == NULL) {
        Py_DECREF(words);
        return NULL;
    }
    PyTuple_SET_ITEM(words, MT_N, index);
    if (self->has_next) return Py_BuildValue("(iNd)", 3, words, self->gauss_next);
    return Py_BuildValue("(iNO)", 3, words, Py_None);
}

/* sensor.py's _count: round half to even, saturated at int16; a NaN or an infinity raises as round() does */
static int count(double x, long *out) {
    if (isnan(x)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
        return -1;
    }
    if (isinf(x)) {
        PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
        return -1;
    }
    double c = nearbyint(x);
    *out = c < -32768.0 ? -32768 : c > 32767.0 ? 32767 : (long)c;
    return 0;
}

static void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void mat_vec(const double *m, const double *v, double *out) {
    for (int i = 0; i < 3; i++) out[i] = m[3 * i] * v[0] + m[3 * i + 1] * v[1] + m[3 * i + 2] * v[2];
}

#define G0_M_S2 9.80665

/* ImuSensor.read's arithmetic on a[0..8] = (roll, pitch, w0, w1, w2, wdot0, wdot1, wdot2, centripetal): the six
 * counts (gx, gy, gz, ax, ay, az) */
static int reading(ImuKernel *self, const double *a, long *out) {
    double roll = a[0], pitch = a[1], w[3] = {a[2], a[3], a[4]}, wdot[3] = {a[5], a[6], a[7]}, c = a[8];
    double tangential[3], ww[3], centripetal[3], acc[3], f[3], fb[3], wb[3];
    cross(wdot, self->lever, tangential);
    cross(w, self->lever, ww);
    cross(w, ww, centripetal);
    for (int i = 0; i < 3; i++) acc[i] = tangential[i] + centripetal[i];
    double sphi = sin(roll), cphi = cos(roll), cth = cos(pitch);
    double g0 = -G0_M_S2 * sin(pitch), g1 = G0_M_S2 * sphi * cth, g2 = G0_M_S2 * cphi * cth;
    double ay = c * cphi, az = -c * sphi;
    f[0] = acc[0] - g0;
    f[1] = acc[1] + ay - g1;
    f[2] = acc[2] + az - g2;
    mat_vec(self->m, f, fb);
    mat_vec(self->m, w, wb);
    double n[6];
    for (int i = 0; i < 6; i++) n[i] = gauss(self);
    double gn = self->gyro_noise, an = self->accel_noise, kg = self->gyro_lsb, ka = self->accel_lsb;
    for (int i = 0; i < 3; i++) {
        if (count((wb[i] + self->bias[i] + gn * n[i]) / kg, &out[i]) < 0) return -1;
    }
    for (int i = 0; i < 3; i++) {
        if (count((self->scale[i] * fb[i] + self->offset[i] + an * n[3 + i]) / ka, &out[3 + i]) < 0) return -1;
    }
    return 0;
}

/* read(roll, pitch, w0, w1, w2, wdot0, wdot1, wdot2, centripetal) -> (gx, gy, gz, ax, ay, az) counts */
static PyObject *ImuKernel_read(ImuKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[9];
    long out[6];
    if (doubles(args, nargs, 9, a, "read") < 0 || reading(self, a, out) < 0) return NULL;
    return Py_BuildValue("(llllll)", out[0], out[1], out[2], out[3], out[4], out[5]);
}

#define IMU_TYPE 0x02
#define IMU_HEAD_BYTES 18 /* docs/protocol.md's IMU frame: type u8, seq u8, t_us u32, six i16 */
#define IMU_NEXT_BYTES 14 /* each later sample: dt_us u16, six i16 */

static void put_u16(unsigned char *b, unsigned long v) {
    b[0] = (unsigned char)(v & 0xFF);
    b[1] = (unsigned char)((v >> 8) & 0xFF);
}

/* CRC-16/CCITT-FALSE, as protocol.crc16 (binascii.crc_hqx from 0xFFFF) */
static unsigned int crc16(const unsigned char *b, size_t n) {
    unsigned int crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (unsigned int)b[i] << 8;
        for (int k = 0; k < 8; k++) crc = crc & 0x8000 ? ((crc << 1) ^ 0x1021) & 0xFFFF : (crc << 1) & 0xFFFF;
    }
    return crc;
}

/* piece(roll, pitch, w0, w1, w2, wdot0, wdot1, wdot2, centripetal, seq, t_us, prev_t_us, seal) -> bytes: one
 * reading as its part of an IMU frame (ImuSensor.piece): a frame's head (prev_t_us < 0) or a later sample (its
 * time step from prev_t_us); with seal, a head made a whole one-sample frame (its CRC appended) */
static PyObject *ImuKernel_piece(ImuKernel *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[9];
    long out[6];
    if (nargs != 13) {
        PyErr_Format(PyExc_TypeError, "piece takes 13 arguments (%zd given)", nargs);
        return NULL;
    }
    if (doubles(args, 9, 9, a, "piece") < 0) return NULL;
    long long seq = PyLong_AsLongLong(args[9]), t_us = PyLong_AsLongLong(args[10]);
    long long prev_t_us = PyLong_AsLongLong(args[11]);
    int seal = PyObject_IsTrue(args[12]);
    if (PyErr_Occurred() || seal < 0 || reading(self, a, out) < 0) return NULL;
    unsigned char b[IMU_HEAD_BYTES + 2];
    unsigned char *counts;
    size_t size;
    if (prev_t_us < 0) {
        unsigned long t = (unsigned long)(t_us & 0xFFFFFFFF);
        b[0] = IMU_TYPE;
        b[1] = (unsigned char)(seq & 0xFF);
        put_u16(b + 2, t & 0xFFFF);
        put_u16(b + 4, t >> 16);
        counts = b + 6;
        size = IMU_HEAD_BYTES;
    } else {
        long long dt = (t_us - prev_t_us) & 0xFFFFFFFF;
        if (dt > 0xFFFF) {
            PyErr_SetString(PyExc_ValueError, "batched samples must be < 65.536 ms apart");
            return NULL;
        }
        put_u16(b, (unsigned long)dt);
        counts = b + 2;
        size = IMU_NEXT_BYTES;
        seal = 0;
    }
    for (int i = 0; i < 6; i++) put_u16(counts + 2 * i, (unsigned long)(out[i] & 0xFFFF));
    if (seal) {
        put_u16(b + size, crc16(b, size));
        size += 2;
    }
    return PyBytes_FromStringAndSize((const char *)b, (Py_ssize_t)size);
}

static PyMethodDef ImuKernel_methods[] = {
    {"read", (PyCFunction)(void (*)(void))ImuKernel_read, METH_FASTCALL, "one reading, as raw counts"},
    {"piece", (PyCFunction)(void (*)(void))ImuKernel_piece, METH_FASTCALL, "one reading, as its IMU frame's bytes"},
    {"getstate", (PyCFunction)ImuKernel_getstate, METH_NOARGS, "the noise generator's random.Random state"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ImuKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.sim._kernel.ImuKernel",
    .tp_basicsize = sizeof(ImuKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The IMU's reading of a motion, with its noise generator",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)ImuKernel_init,
    .tp_methods = ImuKernel_methods,
};

/* ---- the firmware's COMMAND ----------------------------------------------------------------------- */

#define COMMAND_TYPE 0x10
#define COMMAND_AUTH 0x80
#define COMMAND_BYTES 12 /* type u8, flags u8, counter u32, port i16, starboard i16, CRC u16 */

static long get_i16(const unsigned char *b) {
    long v = (long)b[0] | ((long)b[1] << 8);
    return v >= 0x8000 ? v - 0x10000 : v;
}

/* plain_command(raw) -> (flags, counter, port_cdeg, starboard_cdeg) for a whole, unsigned COMMAND (its length, type
 * and CRC right, no AUTH flag); None for any other bytes, which protocol.decode then judges (FirmwareCore.on_frame) */
static PyObject *plain_command(PyObject *Py_UNUSED(module), PyObject *raw) {
    char *data;
    Py_ssize_t n;
    if (PyBytes_AsStringAndSize(raw, &data, &n) < 0) return NULL;
    const unsigned char *b = (const unsigned char *)data;
    if (n != COMMAND_BYTES || b[0] != COMMAND_TYPE || (b[1] & COMMAND_AUTH)) Py_RETURN_NONE;
    if (crc16(b, COMMAND_BYTES - 2) != ((unsigned int)b[10] | ((unsigned int)b[11] << 8))) Py_RETURN_NONE;
    unsigned long counter = (unsigned long)b[2] | ((unsigned long)b[3] << 8) | ((unsigned long)b[4] << 16)
                            | ((unsigned long)b[5] << 24);
    return Py_BuildValue("(ikll)", (int)b[1], counter, get_i16(b + 6), get_i16(b + 8));
}

static PyMethodDef module_methods[] = {
    {"plain_command", (PyCFunction)plain_command, METH_O, "an unsigned COMMAND's fields, or None"},
    {NULL, NULL, 0, NULL},
};

/* ---- the module -------------------------------------------------------------------------------- */

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "hpsctl.sim._kernel", "The simulated board's physics, compiled", -1, module_methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&RollKernelType) < 0 || PyType_Ready(&ImuKernelType) < 0) return NULL;
    PyObject *mod = PyModule_Create(&kernel_module);
    if (mod == NULL) return NULL;
    Py_INCREF(&RollKernelType);
    Py_INCREF(&ImuKernelType);
    if (PyModule_AddObject(mod, "RollKernel", (PyObject *)&RollKernelType) < 0
        || PyModule_AddObject(mod, "ImuKernel", (PyObject *)&ImuKernelType) < 0
        || PyModule_AddIntConstant(mod, "API", API) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
