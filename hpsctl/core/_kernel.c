/* The station's per-sample and per-tick path in C: a sample's place on the board's time line and its counter
 * (core/board_clock.py, core/health.py), its scaling (core/imu.py's Scaler) and core/estimator.py's Kalman roll/pitch
 * filter, and core/control/cascade.py's cascade update (hpsctl/core/kernel.py loads it; docs/benchmarks.md, "The
 * station's kernel").
 *
 * Every function is the arithmetic of the Python it stands in for (estimator.py's _PythonEstimator; the cascade's
 * reference, deadband, rate PID and lift-lag inverse), in the same order, so both give the same bits:
 * tests/core/test_station_kernel.py holds the estimator to it over whole runs, test_cascade_kernel.py the cascade
 * tick by tick. IEEE doubles without contraction (setup.py passes -ffp-contract=off -fno-builtin), the C library's
 * sin, cos, tan, atan2 and sqrt, which are the ones Python's math module calls, with the math module's own special
 * cases (a domain error raises ValueError, atan2's infinities), Python's float modulo, and Python's own math.hypot
 * and (3.12 on) sum() called where their algorithm is the interpreter's (both changed between CPython versions). The constants
 * come from estimator.py, not written again here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>

#define API 4 /* kernel.py refuses a build of another version (an old .so beside edited sources) */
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
    /* the station's Scaler (core/imu.py): its two affine maps, each 9 numbers row by row and 3 offsets */
    double gyro_map[12], accel_map[12];
    char scaled;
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

/* sum(xs[:n]) as Python's sum() of those floats gives it: 3.10 and 3.11 add them in order from 0 (an int, so a
 * first -0.0 gives 0.0, as 0.0 + -0.0 does), 3.12 and later compensate, and that sum is the interpreter's own */
static int py_sum_of(const double *xs, int n, double *out) {
#if PY_VERSION_HEX < 0x030C0000
    double s = 0.0;
    for (int i = 0; i < n; i++) s += xs[i];
    *out = s;
    return 0;
#else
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
    *out = PyFloat_AsDouble(s);
    Py_DECREF(s);
    return PyErr_Occurred() ? -1 : 0;
#endif
}

/* sum(xs[:n]) / n as Python's sum() and len() give it */
static int mean(const double *xs, int n, double *out) {
    double total;
    if (py_sum_of(xs, n, &total) < 0) return -1;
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

/* the floats of a sequence into `out`: exactly `want` of them, or (want < 0) up to -want; how many, or -1 */
static int numbers(PyObject *seq, double *out, int want, const char *name) {
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    Py_ssize_t size = PySequence_Fast_GET_SIZE(fast);
    if (want >= 0 ? size != want : size > -want) {
        Py_DECREF(fast);
        if (want >= 0)
            PyErr_Format(PyExc_ValueError, "%s: %d numbers expected", name, want);
        else
            PyErr_Format(PyExc_ValueError, "%s: %d numbers at most", name, -want);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < size; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return (int)size;
}

static int vec3(PyObject *seq, double *out, const char *name) { return numbers(seq, out, 3, name) < 0 ? -1 : 0; }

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

static PyObject *estimate(Estimator *self);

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
    return estimate(self);
}

/* (roll_rad, rate_rad_s, seeded) after an update */
static PyObject *estimate(Estimator *self) {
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

/* Scaler.gyro and Scaler.accel: m00 * x + m01 * y + m02 * z - b0, row by row; the counts Python ints or floats,
 * taken to doubles as Python's float * int does (PyLong_AsDouble) */
static int scale(const double *m, PyObject *const *counts, double *out) {
    double x[3];
    for (int i = 0; i < 3; i++) {
        x[i] = PyFloat_AsDouble(counts[i]);
        if (x[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    for (int i = 0; i < 3; i++) out[i] = m[3 * i] * x[0] + m[3 * i + 1] * x[1] + m[3 * i + 2] * x[2] - m[9 + i];
    return 0;
}

/* set_scale(gyro_map, accel_map): a Scaler's maps, for update_sample */
static PyObject *Estimator_set_scale(Estimator *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "set_scale takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    if (numbers(args[0], self->gyro_map, 12, "gyro_map") < 0 || numbers(args[1], self->accel_map, 12, "accel_map") < 0)
        return NULL;
    self->scaled = 1;
    Py_RETURN_NONE;
}

/* update_sample(t_s, sample) -> (roll_rad, rate_rad_s, seeded): an ImuSample's counts (items 2 to 7) scaled by the
 * maps of set_scale, then `update` */
static PyObject *Estimator_update_sample(Estimator *self, PyObject *const *args, Py_ssize_t nargs) {
    double w[3], f[3];
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "update_sample takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    if (!self->scaled) {
        PyErr_SetString(PyExc_RuntimeError, "update_sample before set_scale");
        return NULL;
    }
    double t_s = PyFloat_AsDouble(args[0]);
    if (t_s == -1.0 && PyErr_Occurred()) return NULL;
    if (!PyTuple_Check(args[1]) || PyTuple_GET_SIZE(args[1]) != 8) {
        PyErr_SetString(PyExc_TypeError, "update_sample: an ImuSample (8 items) expected");
        return NULL;
    }
    PyObject *const *items = &PyTuple_GET_ITEM(args[1], 0);
    if (scale(self->gyro_map, items + 2, w) < 0 || scale(self->accel_map, items + 5, f) < 0) return NULL;
    if (update(self, t_s, w, f) < 0) return NULL;
    return estimate(self);
}

static PyMethodDef Estimator_methods[] = {
    {"update", (PyCFunction)(void (*)(void))Estimator_update, METH_FASTCALL, "one sample; (roll, rate, seeded)"},
    {"update_sample", (PyCFunction)(void (*)(void))Estimator_update_sample, METH_FASTCALL,
     "one ImuSample's counts, scaled by set_scale's maps; (roll, rate, seeded)"},
    {"set_scale", (PyCFunction)(void (*)(void))Estimator_set_scale, METH_FASTCALL, "a Scaler's two maps"},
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

/* ---- the cascade controller ---------------------------------------------------------------------------------- */

/* core/control/cascade.py's CascadeController.update and set_saturation, over the state of its parts (the roll
 * reference, the deadband, the rate PID with its notch and handover, the lift-lag inverse). The Python objects stay
 * the authority: `load` copies their every number in, `store` writes the state an update moves back; cascade.py
 * loads before an update after any change made in Python, and stores before Python reads or changes a part. */

#define LAGS_MAX 8 /* Wagner's function has two terms; the loader refuses more */

typedef struct {
    PyObject_HEAD
    /* the cascade's own numbers */
    double outer_kp, large_error_gain, large_error_deg, rate_limit_dps, deadband_lead_s;
    /* the roll reference */
    double ref_setpoint_deg, ref_step_deg, ref_deg;
    /* the deadband */
    double width_deg, release_deg, allowance_deg, inside_gain;
    long settle_ticks, settled;
    int active;
    /* the rate PID */
    int has_notch, has_handover, sat_positive, sat_negative;
    double nb[3], na[2], nx1, nx2, ny1, ny2;
    double handover_keep, handover_deg, kp, ki, kd, ff, integral_deg, i_limit_deg, output_limit_deg, dt_s;
    double d_alpha, rate_alpha, rate_filtered, prev_rate, d_filtered;
    /* the lift-lag inverse */
    int has_lag, lags, cut_up, cut_down;
    double shares[LAGS_MAX], keep[LAGS_MAX], states[LAGS_MAX];
    double steady_share, damping_arm_m, speed_m_s, lag_limit_deg, band, building_deg;
} Cascade;

/* sum(map(mul, a, b)) as Python's sum() gives it */
static int dot(const double *a, const double *b, int n, double *out) {
    double products[LAGS_MAX];
    for (int i = 0; i < n; i++) products[i] = a[i] * b[i];
    return py_sum_of(products, n, out);
}

/* x / y, or Python's ZeroDivisionError */
static int divide(double x, double y, double *out) {
    if (y == 0.0) {
        PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
        return -1;
    }
    *out = x / y;
    return 0;
}

static double clamp_abs(double x, double limit) { return x < -limit ? -limit : x > limit ? limit : x; }

/* RollReference.advance */
static double advance(Cascade *c) {
    double gap = c->ref_setpoint_deg - c->ref_deg, step = c->ref_step_deg;
    c->ref_deg = (-step <= gap && gap <= step) ? c->ref_setpoint_deg : c->ref_deg + (gap > 0 ? step : -step);
    return c->ref_deg;
}

/* Deadband.__call__, `predicted` used when `lead` */
static double deadband(Cascade *c, double error, double predicted, int lead) {
    double magnitude = fabs(error);
    if (lead && fabs(predicted) > magnitude) magnitude = fabs(predicted); /* max(): the first unless the second is more */
    if (c->active) {
        if (magnitude <= c->allowance_deg + c->release_deg) {
            c->settled += 1;
            if (c->settled > c->settle_ticks) c->active = 0;
        } else {
            c->settled = 0;
        }
    } else if (magnitude > c->width_deg) {
        c->active = 1;
        c->settled = 0;
    }
    if (!c->active && c->inside_gain == 0.0) return 0.0;
    double a = c->allowance_deg;
    double beyond = error > a ? error - a : error < -a ? error + a : 0.0;
    return c->active ? beyond : c->inside_gain * beyond;
}

/* RatePid.update: the deflection clamped to the output limit, and whether the raw output sat on it */
static int rate_pid(Cascade *c, double setpoint_dps, double rate_dps, int integrate, double *delta, int *saturated) {
    if (c->has_notch) { /* Notch.filter */
        double y = c->nb[0] * rate_dps + c->nb[1] * c->nx1 + c->nb[2] * c->nx2 - c->na[0] * c->ny1 - c->na[1] * c->ny2;
        c->nx2 = c->nx1;
        c->nx1 = rate_dps;
        c->ny2 = c->ny1;
        c->ny1 = y;
        rate_dps = y;
    }
    c->rate_filtered += c->rate_alpha * (rate_dps - c->rate_filtered);
    rate_dps = c->rate_filtered;
    double error = setpoint_dps - rate_dps, accel;
    if (divide(rate_dps - c->prev_rate, c->dt_s, &accel) < 0) return -1;
    c->prev_rate = rate_dps;
    c->d_filtered += c->d_alpha * (accel - c->d_filtered);
    double raw = c->kp * error + c->integral_deg + c->ff * setpoint_dps - c->kd * c->d_filtered + c->handover_deg;
    c->handover_deg *= c->has_handover ? c->handover_keep : 0.0;
    double lim = c->output_limit_deg;
    *saturated = raw >= lim || raw <= -lim;
    int up = raw >= lim || c->sat_positive, down = raw <= -lim || c->sat_negative;
    if (integrate && !((up && error > 0.0) || (down && error < 0.0)))
        c->integral_deg = clamp_abs(c->integral_deg + c->ki * error * c->dt_s, c->i_limit_deg);
    *delta = clamp_abs(raw, lim);
    return 0;
}

/* LiftLagInverse.command: the deflection to send for the PID's `wanted_deg` at the PID's filtered rate */
static int lift_lag(Cascade *c, double wanted_deg, double rate_dps, double *sent_out) {
    double ratio, inflow, raw, held, gaps[LAGS_MAX];
    if (divide(c->damping_arm_m, c->speed_m_s, &ratio) < 0) return -1;
    inflow = ratio * rate_dps;
    if (c->band == 0.0) {
        if (dot(c->shares, c->states, c->lags, &held) < 0 || divide(wanted_deg - inflow - held, c->steady_share,
                                                                   &raw) < 0)
            return -1;
        raw += inflow;
    } else {
        raw = wanted_deg + c->building_deg;
    }
    double sent = clamp_abs(raw, c->lag_limit_deg);
    c->cut_up = raw > sent;
    c->cut_down = raw < sent;
    double q = sent - inflow, building;
    for (int i = 0; i < c->lags; i++) gaps[i] = q - c->states[i];
    if (dot(c->shares, gaps, c->lags, &building) < 0) return -1;
    c->building_deg += c->band * (building - c->building_deg);
    for (int i = 0; i < c->lags; i++) c->states[i] = c->states[i] + c->keep[i] * gaps[i];
    *sent_out = sent;
    return 0;
}

/* CascadeController.update */
static int cascade(Cascade *c, double roll_deg, double rate_dps, double *delta, double *sp, int *saturated) {
    double error = advance(c) - roll_deg;
    double lead = c->ref_deg == c->ref_setpoint_deg ? c->deadband_lead_s : 0.0;
    double acted = lead > 0.0 ? deadband(c, error, error - rate_dps * lead, 1) : deadband(c, error, 0.0, 0);
    double share;
    if (divide(fabs(acted), c->large_error_deg, &share) < 0) return -1;
    double grown = (c->large_error_gain - 1.0) * (share > 1.0 ? 1.0 : share);
    *sp = clamp_abs(c->outer_kp * (1.0 + grown) * acted, c->rate_limit_dps);
    if (rate_pid(c, *sp, rate_dps, c->active, delta, saturated) < 0) return -1;
    if (c->has_lag) {
        if (lift_lag(c, *delta, c->rate_filtered, delta) < 0) return -1;
        *saturated = *saturated || c->cut_up || c->cut_down;
    }
    return 0;
}

/* ---- loading from and storing to the Python objects ---- */

static int get_double(PyObject *o, const char *name, double *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_long(PyObject *o, const char *name, long *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyLong_AsLong(v);
    Py_DECREF(v);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int get_bool(PyObject *o, const char *name, int *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyObject_IsTrue(v);
    Py_DECREF(v);
    return *out < 0 ? -1 : 0;
}

/* the numbers of a sequence attribute: `n` of them, or any number up to LAGS_MAX when *n < 0 (then *n is how many) */
static int get_doubles(PyObject *o, const char *name, double *out, int *n) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    int got = numbers(v, out, *n >= 0 ? *n : -LAGS_MAX, name);
    Py_DECREF(v);
    if (got < 0) return -1;
    *n = got;
    return 0;
}

/* the attribute `name` of `o`, a new reference; None is NULL without an error */
static int get_part(PyObject *o, const char *name, PyObject **out) {
    *out = PyObject_GetAttrString(o, name);
    if (*out == NULL) return -1;
    if (*out == Py_None) Py_CLEAR(*out);
    return 0;
}

static int load_pid(Cascade *c, PyObject *pid) {
    PyObject *notch, *keep;
    int two = 2, three = 3;
    if (get_part(pid, "notch", &notch) < 0) return -1;
    c->has_notch = notch != NULL;
    if (notch != NULL) {
        int bad = get_doubles(notch, "b", c->nb, &three) < 0 || get_doubles(notch, "a", c->na, &two) < 0
                  || get_double(notch, "_x1", &c->nx1) < 0 || get_double(notch, "_x2", &c->nx2) < 0
                  || get_double(notch, "_y1", &c->ny1) < 0 || get_double(notch, "_y2", &c->ny2) < 0;
        Py_DECREF(notch);
        if (bad) return -1;
    }
    if (get_part(pid, "_handover_keep", &keep) < 0) return -1;
    c->has_handover = keep != NULL;
    c->handover_keep = keep == NULL ? 0.0 : PyFloat_AsDouble(keep);
    Py_XDECREF(keep);
    if (PyErr_Occurred()) return -1;
    return get_double(pid, "handover_deg", &c->handover_deg) < 0 || get_double(pid, "kp", &c->kp) < 0
           || get_double(pid, "ki", &c->ki) < 0 || get_double(pid, "kd", &c->kd) < 0 || get_double(pid, "ff", &c->ff) < 0
           || get_double(pid, "integral_deg", &c->integral_deg) < 0 || get_double(pid, "i_limit_deg", &c->i_limit_deg) < 0
           || get_double(pid, "output_limit_deg", &c->output_limit_deg) < 0 || get_double(pid, "dt_s", &c->dt_s) < 0
           || get_double(pid, "_d_alpha", &c->d_alpha) < 0 || get_double(pid, "_rate_alpha", &c->rate_alpha) < 0
           || get_double(pid, "_rate_filtered", &c->rate_filtered) < 0 || get_double(pid, "_prev_rate", &c->prev_rate) < 0
           || get_double(pid, "_d_filtered", &c->d_filtered) < 0
           || get_bool(pid, "_saturated_positive", &c->sat_positive) < 0
           || get_bool(pid, "_saturated_negative", &c->sat_negative) < 0 ? -1 : 0;
}

static int load_lag(Cascade *c, PyObject *lag) {
    PyObject *cut;
    int any = -1;
    if (get_doubles(lag, "_shares", c->shares, &any) < 0) return -1;
    c->lags = any;
    if (get_doubles(lag, "_keep", c->keep, &any) < 0 || get_doubles(lag, "states_deg", c->states, &any) < 0
        || get_double(lag, "steady_share", &c->steady_share) < 0 || get_double(lag, "damping_arm_m", &c->damping_arm_m) < 0
        || get_double(lag, "speed_m_s", &c->speed_m_s) < 0 || get_double(lag, "limit_deg", &c->lag_limit_deg) < 0
        || get_double(lag, "_band", &c->band) < 0 || get_double(lag, "building_deg", &c->building_deg) < 0)
        return -1;
    cut = PyObject_GetAttrString(lag, "cut");
    if (cut == NULL) return -1;
    int ok = PyArg_ParseTuple(cut, "pp", &c->cut_up, &c->cut_down);
    Py_DECREF(cut);
    return ok ? 0 : -1;
}

/* load(cascade): every number of a CascadeController and its parts */
static PyObject *Cascade_load(Cascade *self, PyObject *ctrl) {
    PyObject *pid = NULL, *band = NULL, *lag = NULL, *ref = NULL;
    int bad = get_double(ctrl, "outer_kp", &self->outer_kp) < 0
              || get_double(ctrl, "large_error_gain", &self->large_error_gain) < 0
              || get_double(ctrl, "large_error_deg", &self->large_error_deg) < 0
              || get_double(ctrl, "rate_limit_dps", &self->rate_limit_dps) < 0
              || get_double(ctrl, "deadband_lead_s", &self->deadband_lead_s) < 0
              || get_part(ctrl, "_inner", &pid) < 0 || get_part(ctrl, "_deadband", &band) < 0
              || get_part(ctrl, "_lift_lag", &lag) < 0 || get_part(ctrl, "_reference", &ref) < 0;
    if (!bad && (pid == NULL || band == NULL || ref == NULL)) {
        PyErr_SetString(PyExc_TypeError, "a cascade has a rate PID, a deadband and a reference");
        bad = 1;
    }
    bad = bad || get_double(ref, "setpoint_deg", &self->ref_setpoint_deg) < 0
          || get_double(ref, "step_deg", &self->ref_step_deg) < 0 || get_double(ref, "deg", &self->ref_deg) < 0
          || get_double(band, "width_deg", &self->width_deg) < 0 || get_double(band, "release_deg", &self->release_deg) < 0
          || get_double(band, "allowance_deg", &self->allowance_deg) < 0
          || get_double(band, "inside_gain", &self->inside_gain) < 0
          || get_long(band, "settle_ticks", &self->settle_ticks) < 0 || get_long(band, "_settled", &self->settled) < 0
          || get_bool(band, "active", &self->active) < 0 || load_pid(self, pid) < 0;
    self->has_lag = lag != NULL;
    bad = bad || (lag != NULL && load_lag(self, lag) < 0);
    Py_XDECREF(pid);
    Py_XDECREF(band);
    Py_XDECREF(lag);
    Py_XDECREF(ref);
    if (bad) return NULL;
    Py_RETURN_NONE;
}

static int set_double(PyObject *o, const char *name, double x) {
    PyObject *v = PyFloat_FromDouble(x);
    if (v == NULL) return -1;
    int r = PyObject_SetAttrString(o, name, v);
    Py_DECREF(v);
    return r;
}

static int set_long(PyObject *o, const char *name, long x) {
    PyObject *v = PyLong_FromLong(x);
    if (v == NULL) return -1;
    int r = PyObject_SetAttrString(o, name, v);
    Py_DECREF(v);
    return r;
}

static int set_bool(PyObject *o, const char *name, int x) {
    return PyObject_SetAttrString(o, name, x ? Py_True : Py_False);
}

static int store_lag(Cascade *c, PyObject *lag) {
    PyObject *states = PyList_New(c->lags);
    if (states == NULL) return -1;
    for (int i = 0; i < c->lags; i++) {
        PyObject *y = PyFloat_FromDouble(c->states[i]);
        if (y == NULL) {
            Py_DECREF(states);
            return -1;
        }
        PyList_SET_ITEM(states, i, y);
    }
    int r = PyObject_SetAttrString(lag, "states_deg", states);
    Py_DECREF(states);
    if (r < 0 || set_double(lag, "building_deg", c->building_deg) < 0) return -1;
    PyObject *cut = PyTuple_Pack(2, c->cut_up ? Py_True : Py_False, c->cut_down ? Py_True : Py_False);
    if (cut == NULL) return -1;
    r = PyObject_SetAttrString(lag, "cut", cut);
    Py_DECREF(cut);
    return r;
}

/* store(cascade): the state an update or set_saturation moves, back into the Python objects */
static PyObject *Cascade_store(Cascade *self, PyObject *ctrl) {
    PyObject *pid = NULL, *band = NULL, *lag = NULL, *ref = NULL, *notch = NULL;
    int bad = get_part(ctrl, "_inner", &pid) < 0 || get_part(ctrl, "_deadband", &band) < 0
              || get_part(ctrl, "_lift_lag", &lag) < 0 || get_part(ctrl, "_reference", &ref) < 0;
    if (!bad && (pid == NULL || band == NULL || ref == NULL || (lag == NULL) != !self->has_lag)) {
        PyErr_SetString(PyExc_TypeError, "not the cascade this kernel was loaded from");
        bad = 1;
    }
    bad = bad || set_double(ref, "deg", self->ref_deg) < 0 || set_bool(band, "active", self->active) < 0
          || set_long(band, "_settled", self->settled) < 0 || get_part(pid, "notch", &notch) < 0;
    if (!bad && notch != NULL)
        bad = set_double(notch, "_x1", self->nx1) < 0 || set_double(notch, "_x2", self->nx2) < 0
              || set_double(notch, "_y1", self->ny1) < 0 || set_double(notch, "_y2", self->ny2) < 0;
    bad = bad || set_double(pid, "handover_deg", self->handover_deg) < 0
          || set_double(pid, "integral_deg", self->integral_deg) < 0
          || set_double(pid, "_rate_filtered", self->rate_filtered) < 0
          || set_double(pid, "_prev_rate", self->prev_rate) < 0 || set_double(pid, "_d_filtered", self->d_filtered) < 0
          || set_bool(pid, "_saturated_positive", self->sat_positive) < 0
          || set_bool(pid, "_saturated_negative", self->sat_negative) < 0
          || (lag != NULL && store_lag(self, lag) < 0);
    Py_XDECREF(pid);
    Py_XDECREF(band);
    Py_XDECREF(lag);
    Py_XDECREF(ref);
    Py_XDECREF(notch);
    if (bad) return NULL;
    Py_RETURN_NONE;
}

/* update(roll_deg, rate_dps) -> (delta_deg, rate_setpoint_dps, engaged, saturated) */
static PyObject *Cascade_update(Cascade *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "update takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    double roll = PyFloat_AsDouble(args[0]);
    if (roll == -1.0 && PyErr_Occurred()) return NULL;
    double rate = PyFloat_AsDouble(args[1]);
    if (rate == -1.0 && PyErr_Occurred()) return NULL;
    double delta, sp;
    int saturated;
    if (cascade(self, roll, rate, &delta, &sp, &saturated) < 0) return NULL;
    PyObject *out = PyTuple_New(4); /* made directly: Py_BuildValue reads its format string at every tick */
    if (out == NULL) return NULL;
    PyObject *delta_o = PyFloat_FromDouble(delta), *sp_o = PyFloat_FromDouble(sp);
    if (delta_o == NULL || sp_o == NULL) {
        Py_XDECREF(delta_o);
        Py_XDECREF(sp_o);
        Py_DECREF(out);
        return NULL;
    }
    PyTuple_SET_ITEM(out, 0, delta_o);
    PyTuple_SET_ITEM(out, 1, sp_o);
    PyTuple_SET_ITEM(out, 2, PyBool_FromLong(self->active));
    PyTuple_SET_ITEM(out, 3, PyBool_FromLong(saturated));
    return out;
}

/* set_saturation(positive, negative): CascadeController.set_saturation, the lag's own cut added */
static PyObject *Cascade_set_saturation(Cascade *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "set_saturation takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    int positive = PyObject_IsTrue(args[0]), negative = PyObject_IsTrue(args[1]);
    if (positive < 0 || negative < 0) return NULL;
    int lag_up = self->has_lag && self->cut_up, lag_down = self->has_lag && self->cut_down;
    self->sat_positive = positive || lag_up;
    self->sat_negative = negative || lag_down;
    Py_RETURN_NONE;
}

static PyMethodDef Cascade_methods[] = {
    {"update", (PyCFunction)(void (*)(void))Cascade_update, METH_FASTCALL,
     "one tick; (delta_deg, rate_setpoint_dps, engaged, saturated)"},
    {"set_saturation", (PyCFunction)(void (*)(void))Cascade_set_saturation, METH_FASTCALL,
     "the mixer's cut fins: the rate PID integrates no further that way"},
    {"load", (PyCFunction)Cascade_load, METH_O, "every number of a CascadeController and its parts"},
    {"store", (PyCFunction)Cascade_store, METH_O, "the state back into a CascadeController's parts"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject CascadeType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.core._kernel.Cascade",
    .tp_basicsize = sizeof(Cascade),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The cascade controller's per-tick update over the numbers of its Python parts",
    .tp_new = PyType_GenericNew,
    .tp_methods = Cascade_methods,
};

/* ---- a sample's place on the board's time line, and its counter ---------------------------------------------- */

/* core/board_clock.py's BoardClock.place and core/health.py's SampleSequence.classify: integer arithmetic on board
 * time and counters (Python's ints, here int64: board time in us, counters u8) and the same float comparisons.
 * Their Python classes keep their own code where this was not built; tests/core/test_station_kernel.py holds the
 * two to the same answers and state. */

typedef struct {
    PyObject_HEAD
    PyObject *forward, *behind, *backwards, *ahead; /* board_clock.Step's members, handed over */
    double ahead_ratio, ahead_slack_s, backwards_s;
    int started;
    long long raw, newest_us;
    double newest_host_s;
} Clock;

static int Clock_init(Clock *self, PyObject *args, PyObject *kwds) {
    static char *names[] = {"forward", "behind", "backwards", "ahead", "ahead_ratio", "ahead_slack_s", "backwards_s",
                            NULL};
    PyObject *f, *b, *bw, *a;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "$OOOOddd", names, &f, &b, &bw, &a, &self->ahead_ratio,
                                     &self->ahead_slack_s, &self->backwards_s))
        return -1;
    Py_INCREF(f);
    Py_INCREF(b);
    Py_INCREF(bw);
    Py_INCREF(a);
    Py_XSETREF(self->forward, f);
    Py_XSETREF(self->behind, b);
    Py_XSETREF(self->backwards, bw);
    Py_XSETREF(self->ahead, a);
    self->started = 0;
    return 0;
}

static void Clock_dealloc(Clock *self) {
    Py_XDECREF(self->forward);
    Py_XDECREF(self->behind);
    Py_XDECREF(self->backwards);
    Py_XDECREF(self->ahead);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Clock_reset(Clock *self, PyObject *Py_UNUSED(ignored)) {
    self->started = 0;
    self->newest_us = 0;
    self->newest_host_s = 0.0;
    Py_RETURN_NONE;
}

/* (which, us): the pair made directly, not by Py_BuildValue, which reads its format string at every sample */
static PyObject *step(PyObject *which, long long us) {
    PyObject *n = PyLong_FromLongLong(us);
    if (n == NULL) return NULL;
    PyObject *pair = PyTuple_Pack(2, which, n);
    Py_DECREF(n);
    return pair;
}

/* place(raw_us, host_s) -> (Step, us since the first sample) */
static PyObject *Clock_place(Clock *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "place takes 2 arguments (%zd given)", nargs);
        return NULL;
    }
    long long raw = PyLong_AsLongLong(args[0]);
    if (raw == -1 && PyErr_Occurred()) return NULL;
    double host_s = PyFloat_AsDouble(args[1]);
    if (host_s == -1.0 && PyErr_Occurred()) return NULL;
    if (!self->started) {
        self->started = 1;
        self->raw = raw;
        self->newest_host_s = host_s;
        return step(self->forward, 0);
    }
    long long d = (long long)((unsigned long long)(raw - self->raw + 0x80000000LL) & 0xFFFFFFFFULL) - 0x80000000LL;
    if (d > 0) {
        double since = host_s - self->newest_host_s;
        double allowed_s = self->ahead_ratio * (since > 0.0 ? since : 0.0) + self->ahead_slack_s; /* max(0.0, .) */
        if ((double)d * 1e-6 > allowed_s) return step(self->ahead, self->newest_us + d);
        self->raw = raw;
        self->newest_us += d;
        self->newest_host_s = host_s;
        return step(self->forward, self->newest_us);
    }
    if ((double)(-d) > self->backwards_s * 1e6) return step(self->backwards, self->newest_us + d);
    return step(self->behind, self->newest_us + d);
}

static PyMethodDef Clock_methods[] = {
    {"place", (PyCFunction)(void (*)(void))Clock_place, METH_FASTCALL, "(step, us since the first sample)"},
    {"reset", (PyCFunction)Clock_reset, METH_NOARGS, "forget every sample"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ClockType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.core._kernel.Clock",
    .tp_basicsize = sizeof(Clock),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "BoardClock's time line",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Clock_init,
    .tp_dealloc = (destructor)Clock_dealloc,
    .tp_methods = Clock_methods,
};

#define SEQ_WINDOW 256
#define SEQ_HALF 128
#define SEQ_SEEN 1
#define SEQ_MISSING 2

static PyObject *s_new, *s_duplicate, *s_late; /* classify's answers, interned */

typedef struct {
    PyObject_HEAD
    int has_newest;
    long long newest, newest_t, lost, duplicates, reordered;
    unsigned char seen[SEQ_WINDOW];
} Sequence;

/* a bytearray's index as Python takes it (negative from the end), or IndexError */
static int seq_index(long long seq, int *out) {
    long long i = seq < 0 ? seq + SEQ_WINDOW : seq;
    if (i < 0 || i >= SEQ_WINDOW) {
        PyErr_SetString(PyExc_IndexError, "bytearray index out of range");
        return -1;
    }
    *out = (int)i;
    return 0;
}

/* _accept: the newest so far, marked seen */
static int accept(Sequence *q, long long seq, long long t_us) {
    int i = 0;
    q->has_newest = 1;
    q->newest = seq;
    q->newest_t = t_us;
    if (seq_index(seq, &i) < 0) return -1;
    q->seen[i] = SEQ_SEEN;
    return 0;
}

/* round(x) of a float, as Python's float.__round__ gives it: to the nearest, halves to even */
static int py_round(double x, long long *out) {
    double r = round(x);
    if (fabs(x - r) == 0.5) r = 2.0 * round(x / 2.0);
    if (isnan(r)) {
        PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
        return -1;
    }
    if (!(fabs(r) < 9.2e18)) { /* Python's int would hold it; a lost count past int64 is no board's */
        PyErr_SetString(PyExc_OverflowError, "a gap of more samples than int64 holds");
        return -1;
    }
    *out = (long long)r;
    return 0;
}

static PyObject *Sequence_reset(Sequence *self, PyObject *Py_UNUSED(ignored)) {
    self->has_newest = 0;
    self->newest_t = 0;
    memset(self->seen, 0, SEQ_WINDOW);
    Py_RETURN_NONE;
}

/* classify(seq, t_us, period_us) -> 'new', 'duplicate' or 'late' */
static PyObject *Sequence_classify(Sequence *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "classify takes 3 arguments (%zd given)", nargs);
        return NULL;
    }
    long long seq = PyLong_AsLongLong(args[0]), t_us = PyLong_AsLongLong(args[1]);
    if ((seq == -1 || t_us == -1) && PyErr_Occurred()) return NULL;
    double period_us = PyFloat_AsDouble(args[2]);
    if (period_us == -1.0 && PyErr_Occurred()) return NULL;
    int i = 0;
    if (!self->has_newest) return accept(self, seq, t_us) < 0 ? NULL : Py_NewRef(s_new);
    long long dt = (long long)((unsigned long long)(t_us - self->newest_t) & 0xFFFFFFFFULL);
    if (dt < 0x80000000LL && (double)dt > period_us * (SEQ_HALF - 1)) {
        long long n;
        if (period_us == 0.0) {
            PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
            return NULL;
        }
        if (py_round((double)dt / period_us, &n) < 0) return NULL;
        self->lost += n - 1 > 0 ? n - 1 : 0;
        memset(self->seen, 0, SEQ_WINDOW);
        return accept(self, seq, t_us) < 0 ? NULL : Py_NewRef(s_new);
    }
    long long d = (long long)((unsigned long long)(seq - self->newest) & 0xFFULL);
    if (d == 0) {
        self->duplicates += 1;
        return Py_NewRef(s_duplicate);
    }
    if (d < SEQ_HALF) {
        for (long long k = 1; k < d; k++) self->seen[(self->newest + k) & 0xFF] = SEQ_MISSING;
        self->lost += d - 1;
        return accept(self, seq, t_us) < 0 ? NULL : Py_NewRef(s_new);
    }
    if (seq_index(seq, &i) < 0) return NULL;
    if (self->seen[i] == SEQ_SEEN) {
        self->duplicates += 1;
        return Py_NewRef(s_duplicate);
    }
    if (self->seen[i] == SEQ_MISSING) self->lost -= 1;
    self->seen[i] = SEQ_SEEN;
    self->reordered += 1;
    return Py_NewRef(s_late);
}

static PyMethodDef Sequence_methods[] = {
    {"classify", (PyCFunction)(void (*)(void))Sequence_classify, METH_FASTCALL, "'new', 'duplicate' or 'late'"},
    {"reset", (PyCFunction)Sequence_reset, METH_NOARGS, "forget the window"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Sequence_members[] = {
    {"lost", T_LONGLONG, offsetof(Sequence, lost), 0, NULL},
    {"duplicates", T_LONGLONG, offsetof(Sequence, duplicates), 0, NULL},
    {"reordered", T_LONGLONG, offsetof(Sequence, reordered), 0, NULL},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject SequenceType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "hpsctl.core._kernel.Sequence",
    .tp_basicsize = sizeof(Sequence),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "SampleSequence's counters and window",
    .tp_new = PyType_GenericNew,
    .tp_methods = Sequence_methods,
    .tp_members = Sequence_members,
};

/* ---- the module ---------------------------------------------------------------------------------------------- */

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "hpsctl.core._kernel", "The station's estimator and cascade controller, compiled", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&EstimatorType) < 0 || PyType_Ready(&CascadeType) < 0 || PyType_Ready(&ClockType) < 0
        || PyType_Ready(&SequenceType) < 0)
        return NULL;
    s_new = PyUnicode_InternFromString("new");
    s_duplicate = PyUnicode_InternFromString("duplicate");
    s_late = PyUnicode_InternFromString("late");
    if (s_new == NULL || s_duplicate == NULL || s_late == NULL) return NULL;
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
    Py_INCREF(&CascadeType);
    Py_INCREF(&ClockType);
    Py_INCREF(&SequenceType);
    if (PyModule_AddObject(mod, "Estimator", (PyObject *)&EstimatorType) < 0
        || PyModule_AddObject(mod, "Cascade", (PyObject *)&CascadeType) < 0
        || PyModule_AddObject(mod, "Clock", (PyObject *)&ClockType) < 0
        || PyModule_AddObject(mod, "Sequence", (PyObject *)&SequenceType) < 0
        || PyModule_AddIntConstant(mod, "API", API) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
