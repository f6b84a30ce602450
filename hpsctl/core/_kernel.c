/* The station's per-sample estimator in C: core/estimator.py's Kalman roll/pitch filter (hpsctl/core/kernel.py
 * loads it; docs/benchmarks.md, "The station's kernel").
 *
 * Every function is the arithmetic of the Python it stands in for (estimator.py's _PythonEstimator), in the same
 * order, so both give the same bits and tests/core/test_station_kernel.py holds them to it over whole runs: IEEE
 * doubles without contraction (setup.py passes -ffp-contract=off -fno-builtin), the C library's sin, cos, tan,
 * atan2 and sqrt, which are the ones Python's math module calls, with the math module's own special cases (a
 * domain error raises ValueError, atan2's infinities), Python's float modulo, and Python's own math.hypot and
 * sum() called where their algorithm is the interpreter's (both changed between CPython versions). The constants
 * come from estimator.py, not written again here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>

#define API 1 /* kernel.py refuses a build of another version (an old .so beside edited sources) */
#define WINDOW_MAX 16 /* the start-up window holds SEED_SAMPLES samples; the constructor refuses more */

static PyObject *py_hypot; /* math.hypot */
static PyObject *py_sum;   /* builtins.sum */

typedef struct {
    double t, w[3], f[3], ep;
} Sample;

typedef struct {
    PyObject_HEAD
    /* constants (estimator.py's module constants and the settings' derived ones) */
    double r[3];
    int compensate, turn;
    double accel_slow, gate_inv, q_angle, q_bias, rc;
    double accel_noise, bias_start2, inv_g, two_pi, seed_g_lo, seed_g_hi, gap_factor, gap_min_s, higher_order_s;
    double still_rad_s, still_g, still_innovation2, still_min_s;
    int seed_samples;
    /* what the station and the summaries read */
    double speed_m_s, longest_gap_s, roll_rad, pitch_rad, rate_rad_s, bias_rad_s, pitch_bias_rad_s;
    int gaps, samples;
    char initialised, seeded, still;
    /* the filter's own state */
    double t_s, dt_s, p00, p01, p11, turn_bias[2];
    int turn_learns;
    double w[3], wdot[3], dw[3], e[2], de[2], h;
    Sample window[WINDOW_MAX];
    int window_n;
    double still_t0_s;
    long still_n;
    double still_w[3], still_f[3];
} Estimator;

/* ---- the math module's behaviour ----------------------------------------------------------------------------- */

/* math_1's rule for sin, cos, tan and sqrt: a NaN from a number, or an infinity from a finite one, is a ValueError */
static int checked(double x, double r, double *out) {
    if ((isnan(r) && !isnan(x)) || (isinf(r) && isfinite(x))) {
        PyErr_SetString(PyExc_ValueError, "math domain error");
        return -1;
    }
    *out = r;
    return 0;
}

#define M_SIN(x, out) checked((x), sin(x), (out))
#define M_COS(x, out) checked((x), cos(x), (out))
#define M_TAN(x, out) checked((x), tan(x), (out))
#define M_SQRT(x, out) checked((x), sqrt(x), (out))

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

/* Python's float % (Objects/floatobject.c, float_rem) for a divisor that is not zero */
static double py_mod(double vx, double wx) {
    double mod = fmod(vx, wx);
    if (mod) {
        if ((wx < 0) != (mod < 0)) mod += wx;
    } else {
        mod = copysign(0.0, wx);
    }
    return mod;
}

/* math.hypot(x, y), the interpreter's own (its algorithm is not the C library's, and changed in 3.10 and 3.12) */
static int hypot2(double x, double y, double *out) {
    PyObject *args[2] = {PyFloat_FromDouble(x), PyFloat_FromDouble(y)};
    PyObject *r = NULL;
    if (args[0] != NULL && args[1] != NULL) r = PyObject_Vectorcall(py_hypot, args, 2, NULL);
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (r == NULL) return -1;
    *out = PyFloat_AsDouble(r);
    Py_DECREF(r);
    return PyErr_Occurred() ? -1 : 0;
}

/* sum(xs[:n]) / n as Python's sum() and len() give it (3.12 sums floats compensated, 3.10 and 3.11 do not) */
static int mean(const double *xs, int n, double *out) {
    PyObject *list = PyList_New(n);
    if (list == NULL) return -1;
    for (int i = 0; i < n; i++) {
        PyObject *x = PyFloat_FromDouble(xs[i]);
        if (x == NULL) {
            Py_DECREF(list);
            return -1;
        }
        PyList_SET_ITEM(list, i, x);
    }
    PyObject *s = PyObject_CallOneArg(py_sum, list);
    Py_DECREF(list);
    if (s == NULL) return -1;
    double total = PyFloat_AsDouble(s);
    Py_DECREF(s);
    if (total == -1.0 && PyErr_Occurred()) return -1;
    *out = total / (double)n;
    return 0;
}

/* ---- the estimator ------------------------------------------------------------------------------------------- */

/* _restart: the sample history forgotten; the biases and their uncertainty stay */
static void restart(Estimator *k) {
    for (int i = 0; i < 3; i++) k->w[i] = k->wdot[i] = k->dw[i] = k->still_w[i] = k->still_f[i] = 0.0;
    k->e[0] = k->e[1] = k->de[0] = k->de[1] = 0.0;
    k->h = 0.0;
    k->window_n = 0;
    k->still = 1;
    k->still_t0_s = 0.0;
    k->still_n = 0;
}

static void reset(Estimator *k) {
    k->roll_rad = k->pitch_rad = k->rate_rad_s = k->bias_rad_s = k->pitch_bias_rad_s = 0.0;
    k->initialised = 0;
    k->samples = 0;
    k->seeded = 0;
    k->t_s = 0.0;
    k->dt_s = 0.0;
    k->p00 = k->accel_noise;
    k->p01 = 0.0;
    k->p11 = k->bias_start2;
    k->turn_bias[0] = k->turn_bias[1] = 0.0;
    k->turn_learns = 1;
    restart(k);
}

/* _less_path: f less the hull's own acceleration along its curving path, w x (u, 0, 0) */
static void less_path(const Estimator *k, const double *f, const double *w, double *out) {
    double u = k->speed_m_s;
    out[0] = f[0];
    if (!(u != 0.0 && k->turn)) {
        out[1] = f[1];
        out[2] = f[2];
        return;
    }
    out[1] = f[1] - u * (w[2] - k->turn_bias[1]);
    out[2] = f[2] + u * (w[1] - k->turn_bias[0]);
}

/* _at_the_axis: f less the sensor's own acceleration about the axis, w' x r + w x (w x r) */
static void at_the_axis(const double *f, const double *w, const double *wdot, const double *arm, double *out) {
    double p = w[0], q = w[1], r = w[2], wd0 = wdot[0], wd1 = wdot[1], wd2 = wdot[2];
    double rx = arm[0], ry = arm[1], rz = arm[2];
    double ux = q * rz - r * ry, uy = r * rx - p * rz, uz = p * ry - q * rx;
    out[0] = f[0] - (wd1 * rz - wd2 * ry + q * uz - r * uy);
    out[1] = f[1] - (wd2 * rx - wd0 * rz + r * ux - p * uz);
    out[2] = f[2] - (wd0 * ry - wd1 * rx + p * uy - q * ux);
}

/* _euler: the Euler roll and pitch rates of body rates w at roll phi and pitch theta */
static int euler(double phi, double theta, const double *w, double *e) {
    double sphi, cphi, t;
    if (M_SIN(phi, &sphi) < 0 || M_COS(phi, &cphi) < 0 || M_TAN(theta, &t) < 0) return -1;
    e[0] = w[0] + t * (w[1] * sphi + w[2] * cphi);
    e[1] = w[1] * cphi - w[2] * sphi;
    return 0;
}

/* _still_check: whether this sample keeps the start-up's still run going (and, if so, joins its means) */
static int still_check(Estimator *k, const double *w, const double *f) {
    long n = k->still_n;
    double *mw = k->still_w, *mf = k->still_f;
    if (n && (fabs(w[0] - mw[0]) > k->still_rad_s || fabs(f[0] - mf[0]) * k->inv_g > k->still_g
              || fabs(w[1] - mw[1]) > k->still_rad_s || fabs(f[1] - mf[1]) * k->inv_g > k->still_g
              || fabs(w[2] - mw[2]) > k->still_rad_s || fabs(f[2] - mf[2]) * k->inv_g > k->still_g))
        return 0;
    n += 1;
    k->still_n = n;
    double dn = (double)n;
    double w0 = mw[0] + (w[0] - mw[0]) / dn, w1 = mw[1] + (w[1] - mw[1]) / dn, w2 = mw[2] + (w[2] - mw[2]) / dn;
    double f0 = mf[0] + (f[0] - mf[0]) / dn, f1 = mf[1] + (f[1] - mf[1]) / dn, f2 = mf[2] + (f[2] - mf[2]) / dn;
    mw[0] = w0, mw[1] = w1, mw[2] = w2, mf[0] = f0, mf[1] = f1, mf[2] = f2;
    return 1;
}

static void push(Estimator *k, double t_s, const double *w, const double *f, double ep) {
    Sample *s = &k->window[k->window_n++];
    s->t = t_s;
    s->ep = ep;
    for (int i = 0; i < 3; i++) {
        s->w[i] = w[i];
        s->f[i] = f[i];
    }
}

static int start(Estimator *k, double t_s, const double *w, const double *f) {
    double g3[3], g, root, hyp;
    less_path(k, f, w, g3);
    double fx = g3[0], fy = g3[1], fz = g3[2];
    if (M_SQRT(fx * fx + fy * fy + fz * fz, &root) < 0) return -1;
    g = root * k->inv_g;
    if (!(k->seed_g_lo <= g && g <= k->seed_g_hi)) return 0; /* seed from a sample that shows gravity */
    k->samples = 1;
    k->seeded = k->seed_samples <= 1;
    if (hypot2(fy, fz, &hyp) < 0) return -1;
    double phi = py_atan2(-fy, -fz), theta = py_atan2(fx, hyp);
    k->roll_rad = phi;
    k->pitch_rad = theta;
    k->t_s = t_s;
    for (int i = 0; i < 3; i++) k->w[i] = w[i];
    k->initialised = 1;
    k->rate_rad_s = w[0] - k->bias_rad_s;
    if (euler(phi, theta, w, k->e) < 0) return -1;
    k->p00 = k->accel_noise;
    k->p01 = 0.0;
    k->window_n = 0;
    push(k, t_s, w, f, k->e[0]);
    k->still = (char)still_check(k, w, f);
    k->still_t0_s = t_s;
    return 0;
}

static int gap(Estimator *k, double t_s, double dt, const double *w, const double *f) {
    k->gaps += 1;
    k->turn_learns = 0;
    k->longest_gap_s = dt > k->longest_gap_s ? dt : k->longest_gap_s; /* max(longest, dt) */
    k->initialised = 0;
    restart(k);
    k->p11 += k->q_bias * dt;
    return start(k, t_s, w, f);
}

/* _seed: roll and pitch restarted from the whole start-up window, the lever arm compensated */
static int seed(Estimator *k) {
    int n = k->window_n;
    Sample win[WINDOW_MAX];
    memcpy(win, k->window, sizeof(Sample) * (size_t)n);
    k->window_n = 0;
    double rolls[WINDOW_MAX], pitches[WINDOW_MAX];
    int m = 0;
    double carried = 0.0, b = k->bias_rad_s, wdot[3] = {0.0, 0.0, 0.0};
    for (int i = n - 1; i >= 0; i--) {
        const Sample *s = &win[i];
        double t = s->t, ep = s->ep, f3[3] = {s->f[0], s->f[1], s->f[2]}, c3[3];
        if (i < n - 1) carried += (0.5 * (ep + win[i + 1].ep) - b) * (win[i + 1].t - t);
        const Sample *lo = &win[i - 1 > 0 ? i - 1 : 0], *hi = &win[i + 1 < n - 1 ? i + 1 : n - 1];
        double span = hi->t - lo->t;
        if (span <= 0.0) continue;
        double wd[3] = {(hi->w[0] - lo->w[0]) / span, (hi->w[1] - lo->w[1]) / span, (hi->w[2] - lo->w[2]) / span};
        if (i == n - 1) {
            wdot[0] = wd[0], wdot[1] = wd[1], wdot[2] = wd[2];
        }
        if (k->compensate) {
            at_the_axis(f3, s->w, wd, k->r, c3);
            f3[0] = c3[0], f3[1] = c3[1], f3[2] = c3[2];
        }
        less_path(k, f3, s->w, c3);
        double fx = c3[0], fy = c3[1], fz = c3[2], root, hyp;
        if (M_SQRT(fx * fx + fy * fy + fz * fz, &root) < 0) return -1;
        if (fabs(root * k->inv_g - 1.0) * k->gate_inv >= 1.0) continue; /* not gravity: a knock */
        if (hypot2(fy, fz, &hyp) < 0) return -1;
        rolls[m] = py_atan2(-fy, -fz) + carried;
        pitches[m++] = py_atan2(fx, hyp);
    }
    if (!m) return 0;
    double roll, pitch;
    if (mean(rolls, m, &roll) < 0 || mean(pitches, m, &pitch) < 0) return -1;
    k->roll_rad = py_mod(roll + M_PI, k->two_pi) - M_PI;
    k->pitch_rad = pitch;
    if (k->compensate) {
        k->wdot[0] = wdot[0], k->wdot[1] = wdot[1], k->wdot[2] = wdot[2];
    }
    return 0;
}

/* _still_noise: the accelerometer's attitude noise while the start-up's still run may go on */
static double still_noise(Estimator *k, double t_s, double dt, const double *w, const double *f, double innovation2,
                          double p00) {
    double r_acc = k->accel_noise;
    if (!(still_check(k, w, f) && innovation2 < k->still_innovation2 * (p00 + r_acc))) {
        k->still = 0;
        r_acc += k->accel_slow / dt;
    } else if (t_s - k->still_t0_s < k->still_min_s) {
        r_acc += k->accel_slow / dt;
    } else if (k->turn_learns) {
        k->turn_bias[0] = k->still_w[1];
        k->turn_bias[1] = k->still_w[2];
    }
    return r_acc;
}

/* RollEstimator.update: one sample, board time (s), rate (rad/s), specific force (m/s^2) */
static int update(Estimator *k, double t_s, const double *w, const double *f) {
    if (!k->initialised) return start(k, t_s, w, f);
    double dt = t_s - k->t_s;
    if (dt <= 0.0) return 0;
    double usual = k->dt_s;
    if (dt > k->gap_factor * usual && dt > k->gap_min_s && usual != 0.0) return gap(k, t_s, dt, w, f);
    k->dt_s = usual != 0.0 ? usual + 0.1 * (dt - usual) : dt;
    k->t_s = t_s;
    k->samples += 1;
    k->seeded = k->samples >= k->seed_samples;
    int slow = dt > k->higher_order_s;
    double h = slow ? k->h : 0.0;

    double p = w[0], q = w[1], r = w[2];
    double fx = f[0], fy = f[1], fz = f[2];
    if (k->compensate) {
        const double *pw = k->w;
        double d0 = (p - pw[0]) / dt, d1 = (q - pw[1]) / dt, d2 = (r - pw[2]) / dt;
        if (h != 0.0) {
            double s = dt / (dt + h);
            double dw0 = k->dw[0], dw1 = k->dw[1], dw2 = k->dw[2];
            k->dw[0] = d0, k->dw[1] = d1, k->dw[2] = d2;
            d0 += s * (d0 - dw0);
            d1 += s * (d1 - dw1);
            d2 += s * (d2 - dw2);
        } else if (slow) {
            k->dw[0] = d0, k->dw[1] = d1, k->dw[2] = d2;
        }
        double a = dt / (dt + k->rc);
        double wd0 = k->wdot[0], wd1 = k->wdot[1], wd2 = k->wdot[2];
        wd0 += a * (d0 - wd0);
        wd1 += a * (d1 - wd1);
        wd2 += a * (d2 - wd2);
        k->wdot[0] = wd0, k->wdot[1] = wd1, k->wdot[2] = wd2;
        double c[3];
        at_the_axis(f, w, k->wdot, k->r, c);
        fx = c[0], fy = c[1], fz = c[2];
        k->w[0] = p, k->w[1] = q, k->w[2] = r;
    }
    double u = k->speed_m_s;
    if (u != 0.0 && k->turn) {
        fy -= u * (r - k->turn_bias[1]);
        fz += u * (q - k->turn_bias[0]);
    }

    double phi = k->roll_rad, theta = k->pitch_rad, sphi, cphi, tth;
    if (M_SIN(phi, &sphi) < 0 || M_COS(phi, &cphi) < 0 || M_TAN(theta, &tth) < 0) return -1;
    double ep = p + tth * (q * sphi + r * cphi), et = q * cphi - r * sphi;
    double ep0 = k->e[0], et0 = k->e[1];
    k->e[0] = ep, k->e[1] = et;
    double b = k->bias_rad_s, bt = k->pitch_bias_rad_s;
    phi += (0.5 * (ep + ep0) - b) * dt;
    theta += (0.5 * (et + et0) - bt) * dt;
    double p01 = k->p01, p11 = k->p11;
    double p00 = k->p00 + dt * (dt * p11 - 2.0 * p01 + k->q_angle);
    if (slow) {
        double dp = (ep - ep0) / dt, dtt = (et - et0) / dt;
        if (h != 0.0) {
            double k3 = dt * dt * dt / (6.0 * (dt + h));
            double cp = k3 * (dp - k->de[0]), ct = k3 * (dtt - k->de[1]);
            phi -= cp;
            theta -= ct;
            p00 += cp * cp + ct * ct;
        }
        k->de[0] = dp, k->de[1] = dtt;
    }
    k->h = slow ? dt : 0.0;
    p01 -= dt * p11;
    p11 += k->q_bias * dt;

    double root;
    if (M_SQRT(fx * fx + fy * fy + fz * fz, &root) < 0) return -1;
    double trust = 1.0 - fabs(root * k->inv_g - 1.0) * k->gate_inv;
    if (trust > 0.0) {
        double hyp;
        if (hypot2(fy, fz, &hyp) < 0) return -1;
        double err = py_atan2(-fy, -fz) - phi;
        err = py_mod(err + M_PI, k->two_pi) - M_PI;
        double err_t = py_atan2(fx, hyp) - theta;
        double r_acc = k->still ? still_noise(k, t_s, dt, w, f, err * err + err_t * err_t, p00)
                                : k->accel_noise + k->accel_slow / dt;
        double s_inv = 1.0 / (p00 + r_acc / trust);
        double k0 = p00 * s_inv, k1 = p01 * s_inv;
        phi += k0 * err;
        theta += k0 * err_t;
        k->bias_rad_s = b = b + k1 * err;
        k->pitch_bias_rad_s = bt + k1 * err_t;
        p11 -= k1 * p01;
        p00 -= k0 * p00;
        p01 -= k0 * p01;
    }
    k->p00 = p00, k->p01 = p01, k->p11 = p11;
    k->roll_rad = py_mod(phi + M_PI, k->two_pi) - M_PI;
    k->pitch_rad = theta;
    k->rate_rad_s = p - b;
    if (k->samples <= k->seed_samples) {
        push(k, t_s, w, f, ep);
        if (k->samples == k->seed_samples) return seed(k);
    }
    return 0;
}

/* ---- the Python type ----------------------------------------------------------------------------------------- */

static int vec3(PyObject *seq, double *out, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 3) {
        Py_DECREF(fast);
        PyErr_Format(PyExc_ValueError, "%s: 3 numbers expected", name);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (int i = 0; i < 3; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int Estimator_init(Estimator *self, PyObject *args, PyObject *kwds) {
    static char *names[] = {"lever_arm_m", "compensate", "turn", "accel_slow", "gate_inv", "q_angle", "q_bias", "rc",
                            "accel_noise", "bias_start2", "inv_g", "two_pi", "seed_g_lo", "seed_g_hi", "gap_factor",
                            "gap_min_s", "higher_order_s", "still_rad_s", "still_g", "still_innovation2",
                            "still_min_s", "seed_samples", NULL};
    PyObject *arm;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "$Oppddddddddddddddddddi", names, &arm, &self->compensate,
                                     &self->turn, &self->accel_slow, &self->gate_inv, &self->q_angle, &self->q_bias,
                                     &self->rc, &self->accel_noise, &self->bias_start2, &self->inv_g, &self->two_pi,
                                     &self->seed_g_lo, &self->seed_g_hi, &self->gap_factor, &self->gap_min_s,
                                     &self->higher_order_s, &self->still_rad_s, &self->still_g,
                                     &self->still_innovation2, &self->still_min_s, &self->seed_samples))
        return -1;
    if (vec3(arm, self->r, "lever_arm_m") < 0) return -1;
    if (self->seed_samples < 1 || self->seed_samples > WINDOW_MAX) {
        PyErr_Format(PyExc_ValueError, "seed_samples must be 1 to %d", WINDOW_MAX);
        return -1;
    }
    self->speed_m_s = 0.0;
    self->gaps = 0;
    self->longest_gap_s = 0.0;
    reset(self);
    return 0;
}

static PyObject *Estimator_reset(Estimator *self, PyObject *Py_UNUSED(ignored)) {
    reset(self);
    Py_RETURN_NONE;
}

/* update(t_s, w, f) -> (roll_rad, rate_rad_s, seeded) */
static PyObject *Estimator_update(Estimator *self, PyObject *const *args, Py_ssize_t nargs) {
    double w[3], f[3];
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "update takes 3 arguments (%zd given)", nargs);
        return NULL;
    }
    double t_s = PyFloat_AsDouble(args[0]);
    if ((t_s == -1.0 && PyErr_Occurred()) || vec3(args[1], w, "w") < 0 || vec3(args[2], f, "f") < 0) return NULL;
    if (update(self, t_s, w, f) < 0) return NULL;
    PyObject *out = PyTuple_New(3);
    if (out == NULL) return NULL;
    PyObject *roll = PyFloat_FromDouble(self->roll_rad), *rate = PyFloat_FromDouble(self->rate_rad_s);
    if (roll == NULL || rate == NULL) {
        Py_XDECREF(roll);
        Py_XDECREF(rate);
        Py_DECREF(out);
        return NULL;
    }
    PyTuple_SET_ITEM(out, 0, roll);
    PyTuple_SET_ITEM(out, 1, rate);
    PyTuple_SET_ITEM(out, 2, PyBool_FromLong(self->seeded));
    return out;
}

static PyMethodDef Estimator_methods[] = {
    {"update", (PyCFunction)(void (*)(void))Estimator_update, METH_FASTCALL, "one sample; (roll, rate, seeded)"},
    {"reset", (PyCFunction)Estimator_reset, METH_NOARGS, "forget the state"},
    {NULL, NULL, 0, NULL},
};

#define MEMBER(name, type, flags) {#name, type, offsetof(Estimator, name), flags, NULL}
static PyMemberDef Estimator_members[] = {
    MEMBER(speed_m_s, T_DOUBLE, 0),
    MEMBER(longest_gap_s, T_DOUBLE, READONLY),
    MEMBER(roll_rad, T_DOUBLE, READONLY),
    MEMBER(pitch_rad, T_DOUBLE, READONLY),
    MEMBER(rate_rad_s, T_DOUBLE, READONLY),
    MEMBER(bias_rad_s, T_DOUBLE, READONLY),
    MEMBER(pitch_bias_rad_s, T_DOUBLE, READONLY),
    MEMBER(gaps, T_INT, READONLY),
    MEMBER(samples, T_INT, READONLY),
    MEMBER(initialised, T_BOOL, READONLY),
    MEMBER(seeded, T_BOOL, READONLY),
    MEMBER(still, T_BOOL, READONLY),
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject EstimatorType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.core._kernel.Estimator",
    .tp_basicsize = sizeof(Estimator),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The Kalman roll/pitch filter's state and per-sample update",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Estimator_init,
    .tp_methods = Estimator_methods,
    .tp_members = Estimator_members,
};

/* ---- the module ---------------------------------------------------------------------------------------------- */

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "hpsctl.core._kernel", "The station's estimator, compiled", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&EstimatorType) < 0) return NULL;
    PyObject *math = PyImport_ImportModule("math");
    if (math == NULL) return NULL;
    py_hypot = PyObject_GetAttrString(math, "hypot");
    Py_DECREF(math);
    if (py_hypot == NULL) return NULL;
    PyObject *builtins = PyImport_ImportModule("builtins");
    if (builtins == NULL) return NULL;
    py_sum = PyObject_GetAttrString(builtins, "sum");
    Py_DECREF(builtins);
    if (py_sum == NULL) return NULL;
    PyObject *mod = PyModule_Create(&kernel_module);
    if (mod == NULL) return NULL;
    Py_INCREF(&EstimatorType);
    if (PyModule_AddObject(mod, "Estimator", (PyObject *)&EstimatorType) < 0
        || PyModule_AddIntConstant(mod, "API", API) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
