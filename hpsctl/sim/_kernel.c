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

#define API 8 /* kernel.py refuses a build of another version (an old .so beside edited sources) */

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

/* Python's random.Random: its MT19937 words, their index, and the normal gauss keeps back */
typedef struct {
    uint32_t mt[MT_N];
    int index;
    int has_next;
    double gauss_next;
} Mt;

typedef struct {
    PyObject_HEAD
    double m[9];  /* vehicle to board, row-major */
    double lever[3], scale[3], offset[3], bias[3];
    double gyro_noise, accel_noise, gyro_lsb, accel_lsb;
    Mt rng;
} ImuKernel;

/* CPython's Modules/_randommodule.c, genrand_uint32 */
static uint32_t genrand_uint32(Mt *self) {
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
static double uniform(Mt *self) {
    uint32_t a = genrand_uint32(self) >> 5, b = genrand_uint32(self) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

/* random.Random.gauss(0.0, 1.0): Box-Muller pairs, the second normal kept for the next call */
static double gauss(Mt *self) {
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
static int set_state(Mt *self, PyObject *state) {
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
    return set_state(&self->rng, state);
}

static PyObject *get_state(const Mt *self) {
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

static PyObject *ImuKernel_getstate(ImuKernel *self, PyObject *Py_UNUSED(ignored)) { return get_state(&self->rng); }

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
    for (int i = 0; i < 6; i++) n[i] = gauss(&self->rng);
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

/* a reading's six counts as its part of an IMU frame into b (IMU_HEAD_BYTES + 2 long): its size, or -1 (an error
 * set) for a later sample 65.536 ms or more after the one before */
static Py_ssize_t pack_piece(const long *out, long long seq, long long t_us, long long prev_t_us, int seal,
                             unsigned char *b) {
    unsigned char *counts;
    Py_ssize_t size;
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
            return -1;
        }
        put_u16(b, (unsigned long)dt);
        counts = b + 2;
        size = IMU_NEXT_BYTES;
        seal = 0;
    }
    for (int i = 0; i < 6; i++) put_u16(counts + 2 * i, (unsigned long)(out[i] & 0xFFFF));
    if (seal) {
        put_u16(b + size, crc16(b, (size_t)size));
        size += 2;
    }
    return size;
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
    Py_ssize_t size = pack_piece(out, seq, t_us, prev_t_us, seal, b);
    if (size < 0) return NULL;
    return PyBytes_FromStringAndSize((const char *)b, size);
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

/* ---- the board's event loop ------------------------------------------------------------------------ */

/* SimBoard.advance_to's iterations while each is plain: the plant's and the horizontal plane's step between
 * events, the servo pulse with its random moment, the failsafe's poll, a sample sent alone as a whole IMU frame,
 * and host frames that are unsigned COMMANDs the session's holder applies; STATUS, HEALTH and HELLO at the end of
 * an iteration are SimBoard._reports', called on the state written back. An iteration with anything else in it (a
 * batch, an OPEN, a refusal, a key, the divers' hold, a pose, a script's next span, the integrator's stiffness
 * check or a divergence) is handed back before it starts, and the board's Python runs it: the firmware's rules
 * other than a plain COMMAND's stay hps_core.cpp's twin in firmware.py alone. Every value is read from the board's
 * objects at the call and written back at its end (and around _reports): the Python sees the same state, but for
 * the send a sample's frame goes to (SimBoard._emit, within the call), which sees the board's time alone. */

#define NEVER INT64_MAX
#define CDEG_LIMIT 9000  /* protocol.CDEG_LIMIT */
#define COMMAND_NEUTRAL 0x01
#define COMMAND_CLOSE 0x02
#define DEG_RAD (M_PI / 180.0)

/* the verdict on a type's names, kept while the type is unchanged (its version tag) */
typedef struct {
    PyTypeObject *type;
    unsigned int version;
    int plain;
} TypeCheck;

typedef struct {
    PyObject_HEAD
    PyObject *plant, *surge, *horizontal, *inbox, *truth, *power_script, *rudder_script;
    RollKernel *roll;
    ImuKernel *imu;
    Mt rng; /* the disturbance's generator (SimBoard._rng_disturb's, carried over) */
    double odr_hz, disturb_a, sigma, torque_per_w, ripple, pedal, list_moment, list_step, list_step_at, release_s;
    double max_substep, servo_rate;
    double mass, gm, yaw_inertia, arm, rudders, stall, half_rho_s_a;
    int heel_free;
    long long servo_period_us;
    TypeCheck checks[7]; /* objs_of's, in its order */
    PyTypeObject *pose_type; /* core.track.Pose */
    double lever[3];         /* the board's lever arm, vehicle axes (HorizontalPlant.lever_arm_m) */
} BoardKernel;

/* the state one call works on: read from the board's objects, written back to them */
typedef struct {
    long long t_us, boot_us, clock_start_us, periods, next_sample, next_servo, next_status, next_health, next_hello,
        flush_at;
    double servo_port, servo_stbd, random_moment, pilot_power, pilot_rudder; /* a pilot's NaN: the script's */
    double port, stbd, roll, rate, y1, y2, speed, checked_speed;
    double x, y, heading, turn_rate, turn_accel, rudder_deg;
    double power_from, power_until, power_value, rudder_from, rudder_until, rudder_value;
    long long port_cdeg, stbd_cdeg, last_counter, applied_counter, last_valid_us, session_frame_us, failsafe_us,
        fin_limit;
    int commanded, failsafe, override, session, key_error;
    PyObject *session_origin;
    struct Objs *objs; /* the objects it is read from and written to */
} Board;

static PyObject *N_t_us, *N_boot_us, *N_clock_start_us, *N_periods, *N_next_sample_us, *N_next_servo_us,
    *N_next_status_us, *N_next_health_us, *N_next_hello_us, *N_flush_at_us, *N_servo_port_rad, *N_servo_stbd_rad,
    *N_random_moment, *N_pilot_power_w, *N_pilot_rudder_deg, *N_pose_deg, *N_host_connected, *N_batch,
    *N_batch_size, *N_core, *N_port_rad, *N_starboard_rad, *N_roll_rad, *N_rate_rad_s, *N_lift_lag_n_m,
    *N_checked_speed_m_s, *N_speed_m_s, *N_x_m, *N_y_m, *N_heading_rad, *N_turn_rate_rad_s, *N_turn_accel_rad_s2,
    *N_rudder_deg, *N_from_s, *N_until_s, *N_value, *N_port_cdeg, *N_starboard_cdeg, *N_last_counter,
    *N_applied_counter, *N_last_valid_us, *N_commanded, *N_override, *N_session, *N_session_origin,
    *N_session_frame_us, *N_failsafe_us, *N_fin_limit_cdeg, *N_key, *N_key_error, *N_emit, *N_popleft, *N_reports;

static int intern_names(void) {
#define NAME(var, text) \
    if ((var = PyUnicode_InternFromString(text)) == NULL) return -1
    NAME(N_t_us, "t_us"); NAME(N_boot_us, "_boot_us"); NAME(N_clock_start_us, "_clock_start_us");
    NAME(N_periods, "_periods"); NAME(N_next_sample_us, "_next_sample_us"); NAME(N_next_servo_us, "_next_servo_us");
    NAME(N_next_status_us, "_next_status_us"); NAME(N_next_health_us, "_next_health_us");
    NAME(N_next_hello_us, "_next_hello_us"); NAME(N_flush_at_us, "_flush_at_us");
    NAME(N_servo_port_rad, "_servo_port_rad"); NAME(N_servo_stbd_rad, "_servo_stbd_rad");
    NAME(N_random_moment, "_random_moment"); NAME(N_pilot_power_w, "_pilot_power_w");
    NAME(N_pilot_rudder_deg, "_pilot_rudder_deg"); NAME(N_pose_deg, "pose_deg");
    NAME(N_host_connected, "_host_connected"); NAME(N_batch, "_batch"); NAME(N_batch_size, "_batch_size");
    NAME(N_core, "core"); NAME(N_port_rad, "port_rad"); NAME(N_starboard_rad, "starboard_rad");
    NAME(N_roll_rad, "roll_rad"); NAME(N_rate_rad_s, "rate_rad_s"); NAME(N_lift_lag_n_m, "lift_lag_n_m");
    NAME(N_checked_speed_m_s, "_checked_speed_m_s"); NAME(N_speed_m_s, "speed_m_s"); NAME(N_x_m, "x_m");
    NAME(N_y_m, "y_m"); NAME(N_heading_rad, "heading_rad"); NAME(N_turn_rate_rad_s, "turn_rate_rad_s");
    NAME(N_turn_accel_rad_s2, "turn_accel_rad_s2"); NAME(N_rudder_deg, "rudder_deg"); NAME(N_from_s, "_from_s");
    NAME(N_until_s, "_until_s"); NAME(N_value, "_value"); NAME(N_port_cdeg, "port_cdeg");
    NAME(N_starboard_cdeg, "starboard_cdeg"); NAME(N_last_counter, "last_counter");
    NAME(N_applied_counter, "applied_counter"); NAME(N_last_valid_us, "last_valid_us");
    NAME(N_commanded, "commanded"); NAME(N_override, "override"); NAME(N_session, "session");
    NAME(N_session_origin, "session_origin"); NAME(N_session_frame_us, "session_frame_us");
    NAME(N_failsafe_us, "failsafe_us"); NAME(N_fin_limit_cdeg, "fin_limit_cdeg"); NAME(N_key, "key");
    NAME(N_key_error, "key_error"); NAME(N_emit, "_emit"); NAME(N_popleft, "popleft"); NAME(N_reports, "_reports");
#undef NAME
    return 0;
}

/* An object the loop reads and writes, with its __dict__ where generic getattr and setattr go straight to that for
 * every name the loop uses on it (its type has no data descriptor of one: a property, a slot, a mypyc attribute):
 * a lookup in the dict then, not getattr's in the type first and the instance after (the state crosses twice at
 * every run: a third fewer instructions in it); dict NULL: getattr and setattr */
typedef struct {
    PyObject *o, *dict;
} Obj;

static int names_plain(PyTypeObject *t, PyObject **const *names) {
    if (t->tp_getattro != PyObject_GenericGetAttr || t->tp_setattro != PyObject_GenericSetAttr) return 0;
    for (; *names != NULL; names++) {
        PyObject *d = _PyType_Lookup(t, **names); /* borrowed; it also gives the type a version tag */
        if (d != NULL && Py_TYPE(d)->tp_descr_set != NULL) return 0;
    }
    return 1;
}

/* o as an Obj (a new reference to its dict, if it is used; obj_done releases it); -1 on an error */
static int obj_of(TypeCheck *c, PyObject *o, PyObject **const *names, Obj *out) {
    PyTypeObject *t = Py_TYPE(o);
    out->o = o;
    out->dict = NULL;
    if (c->type != t || c->version != t->tp_version_tag || !PyType_HasFeature(t, Py_TPFLAGS_VALID_VERSION_TAG)) {
        c->plain = names_plain(t, names);
        c->type = t;
        c->version = PyType_HasFeature(t, Py_TPFLAGS_VALID_VERSION_TAG) ? t->tp_version_tag : 0;
    }
    if (!c->plain) return 0;
    out->dict = PyObject_GenericGetDict(o, NULL);
    if (out->dict != NULL) return 0;
    if (!PyErr_ExceptionMatches(PyExc_AttributeError)) return -1;
    PyErr_Clear(); /* no __dict__: getattr */
    return 0;
}

static void obj_done(Obj *o) { Py_CLEAR(o->dict); }

/* an attribute, a new reference; NULL with an error set */
static PyObject *get(const Obj *o, PyObject *name) {
    if (o->dict != NULL) {
        PyObject *v = PyDict_GetItemWithError(o->dict, name);
        if (v != NULL) return Py_NewRef(v);
        if (PyErr_Occurred()) return NULL;
    } /* not in the dict: getattr finds it in the type, or raises */
    return PyObject_GetAttr(o->o, name);
}

/* an attribute as a double (an int too); -1 with an error set */
static int get_d(const Obj *o, PyObject *name, double *out) {
    PyObject *v = get(o, name);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

/* an attribute None or a float: NaN for None */
static int get_opt_d(const Obj *o, PyObject *name, double *out) {
    PyObject *v = get(o, name);
    if (v == NULL) return -1;
    *out = v == Py_None ? NAN : PyFloat_AsDouble(v);
    Py_DECREF(v);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

/* an attribute that is an int, or a float time in microseconds (math.inf: NEVER) */
static int get_ll(const Obj *o, PyObject *name, long long *out) {
    PyObject *v = get(o, name);
    if (v == NULL) return -1;
    if (PyFloat_Check(v)) {
        double d = PyFloat_AS_DOUBLE(v);
        *out = isinf(d) && d > 0 ? NEVER : (long long)d;
    } else {
        *out = PyLong_AsLongLong(v);
    }
    Py_DECREF(v);
    return *out == -1 && PyErr_Occurred() ? -1 : 0;
}

static int get_bool(const Obj *o, PyObject *name, int *out) {
    PyObject *v = get(o, name);
    if (v == NULL) return -1;
    *out = PyObject_IsTrue(v);
    Py_DECREF(v);
    return *out < 0 ? -1 : 0;
}

/* an attribute is None: 1, not: 0, an error: -1 */
static int get_none(const Obj *o, PyObject *name) {
    PyObject *v = get(o, name);
    if (v == NULL) return -1;
    int none = v == Py_None;
    Py_DECREF(v);
    return none;
}

/* setattr, or the dict's item (what setattr does without a data descriptor); v's reference taken */
static int set_obj(const Obj *o, PyObject *name, PyObject *v) {
    if (v == NULL) return -1;
    int r = o->dict != NULL ? PyDict_SetItem(o->dict, name, v) : PyObject_SetAttr(o->o, name, v);
    Py_DECREF(v);
    return r;
}

static int set_d(const Obj *o, PyObject *name, double v) { return set_obj(o, name, PyFloat_FromDouble(v)); }

static int set_ll(const Obj *o, PyObject *name, long long v) { return set_obj(o, name, PyLong_FromLongLong(v)); }

/* the objects one call reads and writes, each with the names it uses on them (their types' checks in the kernel) */
struct Objs {
    Obj board, core, plant, surge, horizontal, power, rudder;
};

#define OBJS 7

static PyObject **const BOARD_NAMES[] = {&N_t_us, &N_boot_us, &N_clock_start_us, &N_periods, &N_next_sample_us,
    &N_next_servo_us, &N_next_status_us, &N_next_health_us, &N_next_hello_us, &N_flush_at_us, &N_servo_port_rad,
    &N_servo_stbd_rad, &N_random_moment, &N_pilot_power_w, &N_pilot_rudder_deg, &N_pose_deg, &N_host_connected,
    &N_batch, &N_batch_size, &N_core, NULL};
static PyObject **const CORE_NAMES[] = {&N_key, &N_key_error, &N_port_cdeg, &N_starboard_cdeg, &N_last_counter,
    &N_applied_counter, &N_commanded, &N_override, &N_session, &N_session_origin, &N_session_frame_us,
    &N_failsafe_us, &N_fin_limit_cdeg, &N_last_valid_us, NULL};
static PyObject **const PLANT_NAMES[] = {&N_lift_lag_n_m, &N_port_rad, &N_starboard_rad, &N_roll_rad,
    &N_rate_rad_s, &N_checked_speed_m_s, NULL};
static PyObject **const SURGE_NAMES[] = {&N_speed_m_s, NULL};
static PyObject **const HORIZONTAL_NAMES[] = {&N_x_m, &N_y_m, &N_heading_rad, &N_turn_rate_rad_s,
    &N_turn_accel_rad_s2, &N_rudder_deg, NULL};
static PyObject **const SCRIPT_NAMES[] = {&N_from_s, &N_until_s, &N_value, NULL};

static void objs_done(struct Objs *o) {
    Obj *all[OBJS] = {&o->board, &o->core, &o->plant, &o->surge, &o->horizontal, &o->power, &o->rudder};
    for (int i = 0; i < OBJS; i++) obj_done(all[i]);
}

/* the board and its parts as Objs, `core` the board's firmware now (a boot makes a new one); -1 on an error, every
 * dict released */
static int objs_of(TypeCheck *checks, PyObject *const *given, struct Objs *o) {
    Obj *all[OBJS] = {&o->board, &o->core, &o->plant, &o->surge, &o->horizontal, &o->power, &o->rudder};
    PyObject **const *names[OBJS] = {BOARD_NAMES, CORE_NAMES, PLANT_NAMES, SURGE_NAMES, HORIZONTAL_NAMES,
                                     SCRIPT_NAMES, SCRIPT_NAMES};
    for (int i = 0; i < OBJS; i++) all[i]->dict = NULL;
    for (int i = 0; i < OBJS; i++) {
        if (obj_of(&checks[i], given[i], names[i], all[i]) < 0) {
            objs_done(o);
            return -1;
        }
    }
    return 0;
}

/* the call's state from the board's objects; 1: read, 0: the board is not in a state this loop runs, -1: error */
static int read_board(Board *b) {
    Obj *board = &b->objs->board, *p = &b->objs->plant, *h = &b->objs->horizontal, *c = &b->objs->core;
    int none, connected;
    long long batch_size;
    if ((none = get_none(board, N_pose_deg)) < 1) return none;
    if (get_bool(board, N_host_connected, &connected) < 0 || get_ll(board, N_batch_size, &batch_size) < 0) return -1;
    PyObject *batch = get(board, N_batch);
    if (batch == NULL) return -1;
    Py_ssize_t waiting = PyObject_Length(batch);
    Py_DECREF(batch);
    if (waiting < 0) return -1;
    if (!connected || batch_size != 1 || waiting) return 0;
    if (get_ll(board, N_t_us, &b->t_us) < 0 || get_ll(board, N_boot_us, &b->boot_us) < 0
        || get_ll(board, N_clock_start_us, &b->clock_start_us) < 0 || get_ll(board, N_periods, &b->periods) < 0
        || get_ll(board, N_next_sample_us, &b->next_sample) < 0 || get_ll(board, N_next_servo_us, &b->next_servo) < 0
        || get_ll(board, N_next_status_us, &b->next_status) < 0
        || get_ll(board, N_next_health_us, &b->next_health) < 0
        || get_ll(board, N_next_hello_us, &b->next_hello) < 0 || get_ll(board, N_flush_at_us, &b->flush_at) < 0
        || get_d(board, N_servo_port_rad, &b->servo_port) < 0 || get_d(board, N_servo_stbd_rad, &b->servo_stbd) < 0
        || get_d(board, N_random_moment, &b->random_moment) < 0
        || get_opt_d(board, N_pilot_power_w, &b->pilot_power) < 0
        || get_opt_d(board, N_pilot_rudder_deg, &b->pilot_rudder) < 0)
        return -1;
    if (b->flush_at != NEVER) return 0;
    PyObject *lag = get(p, N_lift_lag_n_m);
    if (lag == NULL) return -1;
    int bad = !PyTuple_Check(lag) || PyTuple_GET_SIZE(lag) != 2;
    if (!bad) {
        b->y1 = PyFloat_AsDouble(PyTuple_GET_ITEM(lag, 0));
        b->y2 = PyFloat_AsDouble(PyTuple_GET_ITEM(lag, 1));
    }
    Py_DECREF(lag);
    if (bad) {
        PyErr_SetString(PyExc_TypeError, "lift_lag_n_m: two floats expected");
        return -1;
    }
    if (PyErr_Occurred() || get_d(p, N_port_rad, &b->port) < 0 || get_d(p, N_starboard_rad, &b->stbd) < 0
        || get_d(p, N_roll_rad, &b->roll) < 0 || get_d(p, N_rate_rad_s, &b->rate) < 0
        || get_d(p, N_checked_speed_m_s, &b->checked_speed) < 0 || get_d(&b->objs->surge, N_speed_m_s, &b->speed) < 0
        || get_d(h, N_x_m, &b->x) < 0 || get_d(h, N_y_m, &b->y) < 0 || get_d(h, N_heading_rad, &b->heading) < 0
        || get_d(h, N_turn_rate_rad_s, &b->turn_rate) < 0 || get_d(h, N_turn_accel_rad_s2, &b->turn_accel) < 0
        || get_d(h, N_rudder_deg, &b->rudder_deg) < 0 || get_d(&b->objs->power, N_from_s, &b->power_from) < 0
        || get_d(&b->objs->power, N_until_s, &b->power_until) < 0
        || get_d(&b->objs->power, N_value, &b->power_value) < 0
        || get_d(&b->objs->rudder, N_from_s, &b->rudder_from) < 0
        || get_d(&b->objs->rudder, N_until_s, &b->rudder_until) < 0
        || get_d(&b->objs->rudder, N_value, &b->rudder_value) < 0)
        return -1;
    if ((none = get_none(c, N_key)) < 1) return none;
    if (get_bool(c, N_key_error, &b->key_error) < 0 || get_ll(c, N_port_cdeg, &b->port_cdeg) < 0
        || get_ll(c, N_starboard_cdeg, &b->stbd_cdeg) < 0 || get_ll(c, N_last_counter, &b->last_counter) < 0
        || get_ll(c, N_applied_counter, &b->applied_counter) < 0 || get_bool(c, N_commanded, &b->commanded) < 0
        || get_bool(c, N_override, &b->override) < 0 || get_bool(c, N_session, &b->session) < 0
        || get_ll(c, N_session_frame_us, &b->session_frame_us) < 0 || get_ll(c, N_failsafe_us, &b->failsafe_us) < 0
        || get_ll(c, N_fin_limit_cdeg, &b->fin_limit) < 0 || (b->failsafe = get_none(c, N_last_valid_us)) < 0)
        return -1;
    if (b->key_error) return 0;
    b->last_valid_us = 0;
    if (!b->failsafe && get_ll(c, N_last_valid_us, &b->last_valid_us) < 0) return -1;
    return 1;
}

/* the state back into the board's objects */
static int write_board(const Board *b) {
    const Obj *board = &b->objs->board, *p = &b->objs->plant, *h = &b->objs->horizontal, *c = &b->objs->core;
    if (set_ll(board, N_t_us, b->t_us) < 0 || set_ll(board, N_periods, b->periods) < 0
        || set_ll(board, N_next_sample_us, b->next_sample) < 0 || set_ll(board, N_next_servo_us, b->next_servo) < 0
        || set_d(board, N_servo_port_rad, b->servo_port) < 0 || set_d(board, N_servo_stbd_rad, b->servo_stbd) < 0
        || set_d(board, N_random_moment, b->random_moment) < 0 || set_d(p, N_port_rad, b->port) < 0
        || set_d(p, N_starboard_rad, b->stbd) < 0 || set_d(p, N_roll_rad, b->roll) < 0
        || set_d(p, N_rate_rad_s, b->rate) < 0 || set_obj(p, N_lift_lag_n_m, Py_BuildValue("(dd)", b->y1, b->y2)) < 0
        || set_d(&b->objs->surge, N_speed_m_s, b->speed) < 0 || set_d(h, N_x_m, b->x) < 0 || set_d(h, N_y_m, b->y) < 0
        || set_d(h, N_heading_rad, b->heading) < 0 || set_d(h, N_turn_rate_rad_s, b->turn_rate) < 0
        || set_d(h, N_turn_accel_rad_s2, b->turn_accel) < 0 || set_d(h, N_rudder_deg, b->rudder_deg) < 0
        || set_ll(c, N_port_cdeg, b->port_cdeg) < 0 || set_ll(c, N_starboard_cdeg, b->stbd_cdeg) < 0
        || set_ll(c, N_last_counter, b->last_counter) < 0 || set_ll(c, N_applied_counter, b->applied_counter) < 0
        || set_obj(c, N_commanded, PyBool_FromLong(b->commanded)) < 0
        || set_ll(c, N_session_frame_us, b->session_frame_us) < 0)
        return -1;
    if (b->failsafe) return set_obj(c, N_last_valid_us, Py_NewRef(Py_None));
    return set_ll(c, N_last_valid_us, b->last_valid_us);
}

/* SimBoard._external_moment at t_s with the pilot's power */
static double external_moment(const BoardKernel *k, const Board *b, double t_s, double power) {
    double heel = 0.0;
    if (!k->heel_free) { /* Scenario.external_moment_n_m */
        double list = k->list_moment + (t_s >= k->list_step_at ? k->list_step : 0.0);
        heel = list != 0.0 ? list * cos(b->roll) : 0.0;
    }
    double propeller = power <= 0.0 || k->torque_per_w == 0.0
                           ? 0.0
                           : k->torque_per_w * power * (1.0 + k->ripple * sin(k->pedal * t_s));
    double m = heel + propeller + b->random_moment;
    return b->turn_rate != 0.0 ? m + k->mass * b->speed * b->turn_rate * k->gm : m;
}

/* HorizontalPlant.step at the surge speed, the hull rolled by roll */
static void horizontal_step(const BoardKernel *k, Board *b, double dt, double speed, double roll) {
    if (speed <= 0.0 || k->rudders == 0.0) {
        b->turn_rate = b->turn_accel = 0.0;
        return;
    }
    double r0 = b->turn_rate;
    if (r0 == 0.0 && b->rudder_deg == 0.0) {
        b->x += speed * cos(b->heading) * dt;
        b->y += speed * sin(b->heading) * dt;
        b->turn_accel = 0.0;
        return;
    }
    double n_r = k->rudders * k->half_rho_s_a * speed * pow(k->arm, 2.0); /* HorizontalPlant.nomoto */
    double gain = speed / k->arm, t = k->yaw_inertia / n_r;
    double m = b->rudder_deg * DEG_RAD < k->stall ? b->rudder_deg * DEG_RAD : k->stall; /* min(stall, x) */
    double delta = m > -k->stall ? m : -k->stall;                                    /* max(-stall, m) */
    double a = exp(-dt / t);
    double target = gain * delta * cos(roll);
    double r1 = target + (r0 - target) * a;
    b->turn_accel = (target - r1) / t;
    if (fabs(r1) < 1e-12 && delta == 0.0) r1 = 0.0;
    double heading = b->heading + 0.5 * (r0 + r1) * dt;
    double mid = 0.5 * (b->heading + heading);
    b->x += speed * cos(mid) * dt;
    b->y += speed * sin(mid) * dt;
    b->heading = heading;
    b->turn_rate = r1;
}

static int in_span(double t, double from, double until) { return from <= t && t < until; }

/* an inbox entry (at_us, frame, peer) due by `now`: 1 with its fields if it is an unsigned COMMAND this session's
 * holder sends with a counter above `last`, in range, neither CLOSE nor under override (FirmwareCore's applied
 * path); 0 for any other (the board's Python takes it) */
static int plain_applied(const Board *b, PyObject *entry, long long last, long long now, long long *counter,
                         int *flags, long *port, long *stbd) {
    if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) != 3) return 0;
    long long at = PyLong_AsLongLong(PyTuple_GET_ITEM(entry, 0));
    if (at == -1 && PyErr_Occurred()) return -1;
    if (at > now) return 0;
    PyObject *raw = PyTuple_GET_ITEM(entry, 1);
    if (!PyBytes_Check(raw) || PyBytes_GET_SIZE(raw) != COMMAND_BYTES) return 0;
    const unsigned char *f = (const unsigned char *)PyBytes_AS_STRING(raw);
    if (f[0] != COMMAND_TYPE || (f[1] & COMMAND_AUTH)) return 0;
    if (crc16(f, COMMAND_BYTES - 2) != ((unsigned int)f[10] | ((unsigned int)f[11] << 8))) return 0;
    if (!b->session || b->override || (f[1] & COMMAND_CLOSE)) return 0;
    int same = PyObject_RichCompareBool(PyTuple_GET_ITEM(entry, 2), b->session_origin, Py_EQ);
    if (same <= 0) return same;
    *counter = (long long)f[2] | ((long long)f[3] << 8) | ((long long)f[4] << 16) | ((long long)f[5] << 24);
    *port = get_i16(f + 6);
    *stbd = get_i16(f + 8);
    *flags = f[1];
    return *counter > last && labs(*port) <= CDEG_LIMIT && labs(*stbd) <= CDEG_LIMIT;
}

/* every inbox entry due by `now` plain_applied, in turn: 1; else 0 (-1: an error) */
static int inbox_plain(const Board *b, PyObject *inbox, long long now) {
    Py_ssize_t n = PyObject_Length(inbox);
    if (n < 0) return -1;
    long long last = b->last_counter, counter;
    int flags;
    long port, stbd;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *entry = PySequence_GetItem(inbox, i);
        if (entry == NULL) return -1;
        long long at = PyTuple_Check(entry) && PyTuple_GET_SIZE(entry) == 3
                           ? PyLong_AsLongLong(PyTuple_GET_ITEM(entry, 0)) : 0;
        int plain = at > now ? 2 : plain_applied(b, entry, last, now, &counter, &flags, &port, &stbd);
        Py_DECREF(entry);
        if (PyErr_Occurred()) return -1;
        if (plain == 2) return 1;
        if (plain != 1) return plain;
        last = counter;
    }
    return 1;
}

/* FirmwareCore._on_command's applied path, for an entry plain_applied passed */
static void apply_command(Board *b, long long counter, int flags, long port, long stbd) {
    long long now = b->t_us - b->boot_us;
    b->last_counter = counter;
    b->session_frame_us = now;
    b->applied_counter = counter;
    b->commanded = 1;
    if (flags & COMMAND_NEUTRAL) {
        b->port_cdeg = b->stbd_cdeg = 0;
    } else {
        long long lim = b->fin_limit;
        b->port_cdeg = port < -lim ? -lim : port > lim ? lim : port;
        b->stbd_cdeg = stbd < -lim ? -lim : stbd > lim ? lim : stbd;
    }
    b->last_valid_us = now;
    b->failsafe = 0;
}

/* the inbox's entries due by now, applied (inbox_plain passed them) */
static int take_commands(Board *b, PyObject *inbox) {
    for (;;) {
        if (PyObject_Length(inbox) <= 0) return PyErr_Occurred() ? -1 : 0;
        PyObject *entry = PySequence_GetItem(inbox, 0);
        if (entry == NULL) return -1;
        long long counter;
        int flags;
        long port, stbd;
        int plain = plain_applied(b, entry, b->last_counter, b->t_us, &counter, &flags, &port, &stbd);
        Py_DECREF(entry);
        if (plain < 0) return -1;
        if (plain == 0) return 0; /* not due: inbox_plain saw every due one plain */
        PyObject *gone = PyObject_CallMethodNoArgs(inbox, N_popleft);
        if (gone == NULL) return -1;
        Py_DECREF(gone);
        apply_command(b, counter, flags, port, stbd);
    }
}

static long long min_ll(long long a, long long b) { return a < b ? a : b; }

/* the plant's step from now to nxt (a step's Python in SimBoard.advance_to): 1 done, 0 handed back (a script's
 * next span, the hold, the stiffness check, a divergence: the Python does it), -1 error */
static int step_to(const BoardKernel *k, Board *b, long long nxt) {
    double t_s = (double)b->t_us * 1e-6, dt = (double)(nxt - b->t_us) * 1e-6;
    if (t_s < k->release_s || (double)nxt * 1e-6 < k->release_s) return 0;
    if (isnan(b->pilot_power) && !in_span(t_s, b->power_from, b->power_until)) return 0;
    if (isnan(b->pilot_rudder) && !in_span(t_s, b->rudder_from, b->rudder_until)) return 0;
    double power = isnan(b->pilot_power) ? b->power_value : b->pilot_power;
    double q = ceil(dt / k->max_substep - 1e-9);
    if (!(q < 2147483647.0)) return 0;
    long n = q < 1.0 ? 1 : (long)q;
    double h = dt / (double)n;
    double st[6] = {b->port, b->stbd, b->roll, b->rate, b->y1, b->y2};
    substeps(k->roll, n, h, k->servo_rate * h, b->servo_port, b->servo_stbd, external_moment(k, b, t_s, power),
             b->speed, st);
    double speed = surge_next(k->roll, dt, power, b->speed);
    if (!(isfinite(st[2]) && isfinite(st[3])) || speed > b->checked_speed) return 0;
    b->port = st[0], b->stbd = st[1], b->roll = st[2], b->rate = st[3], b->y1 = st[4], b->y2 = st[5];
    b->speed = speed;
    b->rudder_deg = isnan(b->pilot_rudder) ? b->rudder_value : b->pilot_rudder;
    horizontal_step(k, b, dt, speed, b->roll);
    b->t_us = nxt;
    return 1;
}

/* SimBoard._attitude and _sample for a sample sent alone: the whole IMU frame */
static PyObject *sample(BoardKernel *k, Board *b) {
    double t_s = (double)b->t_us * 1e-6;
    double power = isnan(b->pilot_power) ? b->power_value : b->pilot_power;
    double s = sin(b->roll), c = cos(b->roll), out[3];
    accel(k->roll, b->roll, b->rate, external_moment(k, b, t_s, power), b->port, b->stbd, b->speed, b->y1, b->y2,
          out);
    double a[9] = {b->roll, 0.0, b->rate, b->turn_rate * s, b->turn_rate * c, out[0], b->turn_accel * s,
                   b->turn_accel * c, b->speed * b->turn_rate};
    long long seq = b->periods & 0xFF, since = b->clock_start_us + b->t_us - b->boot_us;
    long long t = since & 0xFFFFFFFF;
    PyObject *key = PyLong_FromLongLong(seq), *truth = Py_BuildValue("(Ld)", t, b->roll / DEG_RAD);
    int r = key == NULL || truth == NULL ? -1 : PyDict_SetItem(k->truth, key, truth);
    Py_XDECREF(key);
    Py_XDECREF(truth);
    if (r < 0) return NULL;
    b->periods += 1;
    b->next_sample = b->boot_us + (long long)nearbyint((double)b->periods * 1e6 / k->odr_hz);
    long counts[6];
    unsigned char frame[IMU_HEAD_BYTES + 2];
    if (reading(k->imu, a, counts) < 0) return NULL;
    Py_ssize_t size = pack_piece(counts, seq, t, -1, 1, frame);
    return size < 0 ? NULL : PyBytes_FromStringAndSize((const char *)frame, size);
}

/* one iteration of SimBoard.advance_to's loop: 1 done (a frame to send in *frame, or none), 2 done but for the
 * reports due (reports), 0 handed back before it began, -1 error */
static int iteration(BoardKernel *k, Board *b, long long target, PyObject **frame) {
    long long inbox_us = NEVER;
    if (PyObject_Length(k->inbox) > 0) {
        PyObject *head = PySequence_GetItem(k->inbox, 0);
        if (head == NULL) return -1;
        inbox_us = PyTuple_Check(head) && PyTuple_GET_SIZE(head) == 3 ? PyLong_AsLongLong(PyTuple_GET_ITEM(head, 0))
                                                                       : -1;
        Py_DECREF(head);
        if (PyErr_Occurred()) return -1;
        if (inbox_us < 0) return 0;
    }
    long long nxt = min_ll(min_ll(min_ll(b->next_sample, b->next_servo), min_ll(b->next_status, b->next_health)),
                           min_ll(min_ll(b->next_hello, b->flush_at), min_ll(inbox_us, target)));
    long long now = nxt > b->t_us ? nxt : b->t_us;
    if (now >= b->flush_at) return 0;
    double sample_s = (double)now * 1e-6;
    if (now >= b->next_sample && isnan(b->pilot_power) && !in_span(sample_s, b->power_from, b->power_until))
        return 0;
    int plain = inbox_us <= now ? inbox_plain(b, k->inbox, now) : 1;
    if (plain <= 0) return plain;
    if (nxt > b->t_us && (plain = step_to(k, b, nxt)) <= 0) return plain;
    if (inbox_us <= now && take_commands(b, k->inbox) < 0) return -1;
    if (!b->failsafe && now - b->boot_us - b->last_valid_us > b->failsafe_us) { /* FirmwareCore.poll */
        b->failsafe = 1;
        b->port_cdeg = b->stbd_cdeg = 0;
    }
    if (now >= b->next_servo) {
        b->servo_port = (double)b->port_cdeg * 0.01 * DEG_RAD;
        b->servo_stbd = (double)b->stbd_cdeg * 0.01 * DEG_RAD;
        double a = k->disturb_a;
        b->random_moment = a * b->random_moment + k->sigma * sqrt(1.0 - a * a) * gauss(&k->rng);
        b->next_servo += k->servo_period_us;
    }
    if (now >= b->next_sample && (*frame = sample(k, b)) == NULL) return -1;
    return now >= b->next_status || now >= b->next_health || now >= b->next_hello ? 2 : 1;
}

/* SimBoard._reports (STATUS, HEALTH, HELLO: the firmware's rules in firmware.py) at the end of an iteration, on the
 * state written back, which is read again after them: 1 read, 0 not plain any more, -1 error */
static int reports(Board *b) {
    if (write_board(b) < 0) return -1;
    PyObject *now = PyLong_FromLongLong(b->t_us);
    PyObject *done = now == NULL ? NULL : PyObject_CallMethodOneArg(b->objs->board.o, N_reports, now);
    Py_XDECREF(now);
    if (done == NULL) return -1;
    Py_DECREF(done);
    Py_CLEAR(b->session_origin);
    b->session_origin = get(&b->objs->core, N_session_origin);
    return b->session_origin == NULL ? -1 : read_board(b);
}

/* a sample's frame to SimBoard._emit at the end of the iteration that took it, the board's time (the link stamps
 * the frame with it) written first: one call of run to the target, not one a sample (the state's crossing twice) */
static int emit(const Board *b, PyObject *frame) {
    int r = set_ll(&b->objs->board, N_t_us, b->t_us);
    PyObject *done = r < 0 ? NULL : PyObject_CallMethodOneArg(b->objs->board.o, N_emit, frame);
    Py_DECREF(frame);
    Py_XDECREF(done);
    return done == NULL ? -1 : 0;
}

/* run(board, target_us) -> None at the target, or False: the board's Python must run the next iteration */
static PyObject *BoardKernel_run(BoardKernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "run(board, target_us)");
        return NULL;
    }
    long long target = PyLong_AsLongLong(args[1]);
    if (target == -1 && PyErr_Occurred()) return NULL;
    PyObject *core = PyObject_GetAttr(args[0], N_core);
    if (core == NULL) return NULL;
    PyObject *given[OBJS] = {args[0], core, k->plant, k->surge, k->horizontal, k->power_script, k->rudder_script};
    struct Objs objs;
    Board b = {.objs = &objs};
    int r = objs_of(k->checks, given, &objs);
    Py_DECREF(core); /* the board holds it */
    if (r < 0) return NULL;
    b.session_origin = get(&objs.core, N_session_origin);
    r = b.session_origin == NULL ? -1 : read_board(&b);
    int ran = 0;
    while (r == 1) {
        PyObject *frame = NULL;
        r = iteration(k, &b, target, &frame);
        if (r >= 1) ran = 1;
        if (frame != NULL && emit(&b, frame) < 0) r = -1;
        if (r == 2) { /* the state is the board's again after the reports: written only if another iteration runs */
            ran = 0;
            r = reports(&b);
        }
        if (r == 1 && b.t_us >= target) break;
    }
    if (r >= 0 && ran && write_board(&b) < 0) r = -1;
    Py_XDECREF(b.session_origin);
    objs_done(&objs);
    if (r < 0) return NULL;
    return Py_NewRef(r == 1 ? Py_None : Py_False);
}

/* gauss() -> the disturbance generator's next random.Random.gauss(0, 1), for the board's Python iterations */
static PyObject *BoardKernel_gauss(BoardKernel *k, PyObject *Py_UNUSED(ignored)) {
    return PyFloat_FromDouble(gauss(&k->rng));
}

static PyObject *BoardKernel_getstate(BoardKernel *k, PyObject *Py_UNUSED(ignored)) { return get_state(&k->rng); }

/* a Pose of (x, y, heading_deg) as the NamedTuple's own __new__ makes it: tuple.__new__(Pose, values) */
static PyObject *new_pose(PyTypeObject *pose_type, double x, double y, double heading_deg) {
    PyObject *values = Py_BuildValue("(ddd)", x, y, heading_deg);
    PyObject *args = values == NULL ? NULL : PyTuple_Pack(1, values);
    Py_XDECREF(values);
    PyObject *pose = args == NULL ? NULL : PyTuple_Type.tp_new(pose_type, args, NULL);
    Py_XDECREF(args);
    return pose;
}

/* pose() -> SimBoard.true_pose: where the board is (core/track.py's board_offset_m: the hull's track plus its lever
 * arm turned by the heading, the arm's height swinging sideways as the hull rolls) and the hull's heading, in
 * degrees; the loop logs it at every tick */
static PyObject *BoardKernel_pose(BoardKernel *k, PyObject *Py_UNUSED(ignored)) {
    Obj h, p;
    double x, y, heading, roll;
    if (obj_of(&k->checks[4], k->horizontal, HORIZONTAL_NAMES, &h) < 0) return NULL;
    if (obj_of(&k->checks[2], k->plant, PLANT_NAMES, &p) < 0) {
        obj_done(&h);
        return NULL;
    }
    int r = get_d(&h, N_x_m, &x) < 0 || get_d(&h, N_y_m, &y) < 0 || get_d(&h, N_heading_rad, &heading) < 0
            || get_d(&p, N_roll_rad, &roll) < 0;
    obj_done(&h);
    obj_done(&p);
    if (r) return NULL;
    if (isinf(roll) || isinf(heading)) { /* math.cos and math.sin of an infinity */
        PyErr_SetString(PyExc_ValueError, "math domain error");
        return NULL;
    }
    double lx = k->lever[0], ly = k->lever[1], lz = k->lever[2];
    double side = ly * cos(roll) - lz * sin(roll);
    double c = cos(heading), s = sin(heading);
    return new_pose(k->pose_type, x + lx * c - side * s, y + lx * s + side * c, heading / DEG_RAD);
}

static int BoardKernel_init(BoardKernel *k, PyObject *args, PyObject *kwds) {
    static char *names[] = {"plant", "surge", "horizontal", "inbox", "truth", "power_script", "rudder_script",
                            "roll", "imu", "rng_state", "odr_hz", "disturb_a", "sigma", "torque_per_w", "ripple",
                            "pedal", "heel_free", "list_moment", "list_step", "list_step_at", "release_s",
                            "max_substep", "servo_rate", "mass", "gm", "yaw_inertia", "arm", "rudders", "stall",
                            "half_rho_s_a", "servo_period_us", "pose", "lever_arm_m", NULL};
    PyObject *plant, *surge, *horizontal, *inbox, *truth, *power_script, *rudder_script, *roll, *imu, *state, *lever;
    PyTypeObject *pose;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "$OOOOO!OOO!O!Oddddddpddddddddddddd" "LO!O", names, &plant, &surge,
                                     &horizontal, &inbox, &PyDict_Type, &truth, &power_script, &rudder_script,
                                     &RollKernelType, &roll, &ImuKernelType, &imu, &state, &k->odr_hz,
                                     &k->disturb_a, &k->sigma, &k->torque_per_w, &k->ripple, &k->pedal,
                                     &k->heel_free, &k->list_moment, &k->list_step, &k->list_step_at, &k->release_s,
                                     &k->max_substep, &k->servo_rate, &k->mass, &k->gm, &k->yaw_inertia, &k->arm,
                                     &k->rudders, &k->stall, &k->half_rho_s_a, &k->servo_period_us,
                                     &PyType_Type, &pose, &lever))
        return -1;
    if (!PyType_IsSubtype(pose, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "pose: a tuple's subclass (core.track.Pose) expected");
        return -1;
    }
    if (set_state(&k->rng, state) < 0 || seq3(lever, k->lever, 3, "lever_arm_m") < 0) return -1;
    PyObject **slots[] = {&k->plant, &k->surge, &k->horizontal, &k->inbox, &k->truth, &k->power_script,
                          &k->rudder_script, (PyObject **)&k->roll, (PyObject **)&k->imu, (PyObject **)&k->pose_type};
    PyObject *given[] = {plant, surge, horizontal, inbox, truth, power_script, rudder_script, roll, imu,
                         (PyObject *)pose};
    for (int i = 0; i < 10; i++) Py_XSETREF(*slots[i], Py_NewRef(given[i]));
    return 0;
}

static void BoardKernel_dealloc(BoardKernel *k) {
    Py_XDECREF(k->plant);
    Py_XDECREF(k->surge);
    Py_XDECREF(k->horizontal);
    Py_XDECREF(k->inbox);
    Py_XDECREF(k->truth);
    Py_XDECREF(k->power_script);
    Py_XDECREF(k->rudder_script);
    Py_XDECREF(k->roll);
    Py_XDECREF(k->imu);
    Py_XDECREF(k->pose_type);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyMethodDef BoardKernel_methods[] = {
    {"run", (PyCFunction)(void (*)(void))BoardKernel_run, METH_FASTCALL, "SimBoard.advance_to's plain iterations"},
    {"gauss", (PyCFunction)BoardKernel_gauss, METH_NOARGS, "the disturbance generator's next normal"},
    {"getstate", (PyCFunction)BoardKernel_getstate, METH_NOARGS, "the disturbance generator's random.Random state"},
    {"pose", (PyCFunction)BoardKernel_pose, METH_NOARGS, "SimBoard.true_pose"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject BoardKernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.sim._kernel.BoardKernel",
    .tp_basicsize = sizeof(BoardKernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The simulated board's event loop while it is plain",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)BoardKernel_init,
    .tp_dealloc = (destructor)BoardKernel_dealloc,
    .tp_methods = BoardKernel_methods,
};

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
    if (intern_names() < 0 || PyType_Ready(&RollKernelType) < 0 || PyType_Ready(&ImuKernelType) < 0
        || PyType_Ready(&BoardKernelType) < 0)
        return NULL;
    PyObject *mod = PyModule_Create(&kernel_module);
    if (mod == NULL) return NULL;
    Py_INCREF(&RollKernelType);
    Py_INCREF(&ImuKernelType);
    Py_INCREF(&BoardKernelType);
    if (PyModule_AddObject(mod, "RollKernel", (PyObject *)&RollKernelType) < 0
        || PyModule_AddObject(mod, "ImuKernel", (PyObject *)&ImuKernelType) < 0
        || PyModule_AddObject(mod, "BoardKernel", (PyObject *)&BoardKernelType) < 0
        || PyModule_AddIntConstant(mod, "API", API) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
