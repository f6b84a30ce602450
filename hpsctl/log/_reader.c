/* The log reader's chunks in C: a chunk of an hpsctl log's lines turned into the columns replay needs
 * (hpsctl/log/reader.py loads it through core/kernel.py's load_kernel; tests/log/test_reader_kernel.py holds it to
 * the Python reading).
 *
 * `parse` takes the bytes of up to CHUNK_LINES lines and accepts them only when every line is one the careful,
 * line-by-line Python reading (reader.py's _Columns.read) would read without a fault: printable ASCII without a
 * quote, the header's number of fields, a kind of imu, cmd, status or event, and every cell that reading
 * converts a number in the narrow form the log's writer gives (a float's repr, a decimal integer). Anything else
 * (a HELLO, a bad cell, a byte that is not ASCII, a cell that float() would still take, such as "1_0") returns
 * ODD and the Python reads the chunk, naming every bad line; a carriage return that does not end a line returns
 * LONE_CR, since the text reading splits lines there. The numbers are the ones float() and int() give: float()
 * is PyOS_string_to_double on the cell (the same correctly rounded conversion), or, where the digits and the power
 * of ten are exact doubles, the one correctly rounded operation that conversion's result is, or else where
 * Eisel-Lemire's 128-bit product proves the correctly rounded double (cell_float); the
 * checks are the Python's (finite, the counts' ranges, at most 12 characters to an integer).
 *
 * A parsed chunk is a tuple of bytes (each row's kind, its host time, the samples' and the commands' records)
 * with the distinct command states and the lines of the status and event rows, which the Python reads. It
 * pickles as a few flat bytes objects: the reading process sends it to the replaying one as it is, and `rows`
 * makes the typed rows (ImuRow, CmdRow with their ImuSample and Pose) where they are used.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define API 1 /* reader.py refuses a build of another version (an old .so beside edited sources) */
#define MAX_COLUMNS 64 /* a log with more columns is read by the Python */
#define MAX_CELL 48    /* longer than any repr of a float: the Python takes a longer cell */
#define MAX_STATES 32  /* distinct command states in one chunk (the log has a handful) */
#define ODD 0
#define LONE_CR 1

enum { IMU = 0, CMD = 1, OTHER = 2 }; /* a row's code: a sample, a command, or a status or event the Python read */
enum { HAS_ROLL = 1, HAS_RATE = 2, HAS_SP = 4, HAS_TRUTH = 8, HAS_EXCITE = 16, HAS_POSE = 32 };

typedef struct {
    double truth;
    uint32_t t_us;
    int32_t seq, has_truth;
    int32_t counts[6]; /* gx, gy, gz, ax, ay, az: ImuSample's order */
} ImuRecord;

typedef struct {
    double port, stbd, roll, rate, sp, truth, excite, x, y, heading;
    uint32_t state, has;
} CmdRecord;

/* Where the log's header puts each column reader.py reads (-1: not in this log) */
typedef struct {
    Py_ssize_t n_columns, t, kind, board_us, seq, counts[6], port, stbd, roll, rate, sp, state, truth, excite, pose[3];
} Layout;

#define LAYOUT_FIELDS 22

static PyTypeObject *imu_row_type, *imu_sample_type, *cmd_row_type, *pose_type;

static int read_layout(PyObject *seq, Layout *out) {
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) != LAYOUT_FIELDS) {
        PyErr_SetString(PyExc_ValueError, "a layout is a tuple of 22 column indices");
        return -1;
    }
    Py_ssize_t v[LAYOUT_FIELDS];
    for (Py_ssize_t i = 0; i < LAYOUT_FIELDS; i++) {
        v[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(seq, i));
        if (v[i] == -1 && PyErr_Occurred()) return -1;
        /* the count takes 1 to MAX_COLUMNS (split_line fills start[0..count-1]); an index, -1 (not in the log) or
           a cell of the row: one past the count would read a cell no line filled */
        if (i == 0 ? (v[0] < 1 || v[0] > MAX_COLUMNS) : (v[i] < -1 || v[i] >= v[0])) {
            PyErr_SetString(PyExc_ValueError, "a column index out of range");
            return -1;
        }
    }
    Py_ssize_t k = 0;
    out->n_columns = v[k++];
    out->t = v[k++];
    out->kind = v[k++];
    out->board_us = v[k++];
    out->seq = v[k++];
    for (int i = 0; i < 6; i++) out->counts[i] = v[k++];
    out->port = v[k++];
    out->stbd = v[k++];
    out->roll = v[k++];
    out->rate = v[k++];
    out->sp = v[k++];
    out->state = v[k++];
    out->truth = v[k++];
    out->excite = v[k++];
    for (int i = 0; i < 3; i++) out->pose[i] = v[k++];
    /* the columns every row kind needs */
    if (out->t < 0 || out->kind < 0 || out->board_us < 0 || out->seq < 0 || out->port < 0 || out->stbd < 0) {
        PyErr_SetString(PyExc_ValueError, "a layout without a required column");
        return -1;
    }
    for (int i = 0; i < 6; i++) {
        if (out->counts[i] < 0) {
            PyErr_SetString(PyExc_ValueError, "a layout without a required column");
            return -1;
        }
    }
    return 0;
}

/* One line's cells: where each starts and ends */
typedef struct {
    const char *start[MAX_COLUMNS];
    Py_ssize_t len[MAX_COLUMNS];
} Cells;

static int is_digit(char c) { return c >= '0' && c <= '9'; }

/* The powers of ten a double holds exactly */
static const double EXACT_TENS[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                    1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
#define EXACT_MANTISSA (1ULL << 53) /* every integer up to it is a double */
/* one rounding an operation (no x87 extended precision, which would round twice): else no fast path */
#define FAST_PATH (FLT_EVAL_METHOD == 0)

/* A cell's decimal digits as an integer and a power of ten, as far as a uint64 holds them exactly */
typedef struct {
    uint64_t mantissa;
    int exact;          /* the mantissa is every digit's (none lost to a uint64's overflow) */
    Py_ssize_t scale;   /* the digits after the point, less the exponent (while it is short) */
} Decimal;

static void take_digit(Decimal *d, char c) {
    unsigned digit = (unsigned)(c - '0');
    if (d->mantissa > (UINT64_MAX - digit) / 10) d->exact = 0;
    else d->mantissa = d->mantissa * 10 + digit;
}

#ifdef __SIZEOF_INT128__
/* Eisel-Lemire (Lemire 2021, "Number Parsing at a Gigabyte per Second"; Go's strconv eiselLemire64): a repr's
 * 17 digits are past Clinger's 2**53, and PyOS_string_to_double's exact big-number conversion of them is most of
 * a chunk's time. The mantissa times 5**q's first 128 bits gives the double's bits, or says it cannot be sure
 * (a product that a truncated bit could carry into the rounding bit, or a tie), and then the slow path decides.
 * 5**q for q in POW5_MIN..POW5_MAX (a repr in the log needs -27..0): truncated to 128 bits, the top
 * one set (tests/log/test_reader_decimal.py recomputes them) */
#define POW5_MIN (-32)
#define POW5_MAX 32
static const uint64_t POW5[POW5_MAX - POW5_MIN + 1][2] = {
    {0xCFB11EAD453994BA, 0x67DE18EDA5814AF2}, /* 5**-32 */
    {0x81CEB32C4B43FCF4, 0x80EACF948770CED7}, /* 5**-31 */
    {0xA2425FF75E14FC31, 0xA1258379A94D028D}, /* 5**-30 */
    {0xCAD2F7F5359A3B3E, 0x096EE45813A04330}, /* 5**-29 */
    {0xFD87B5F28300CA0D, 0x8BCA9D6E188853FC}, /* 5**-28 */
    {0x9E74D1B791E07E48, 0x775EA264CF55347D}, /* 5**-27 */
    {0xC612062576589DDA, 0x95364AFE032A819D}, /* 5**-26 */
    {0xF79687AED3EEC551, 0x3A83DDBD83F52204}, /* 5**-25 */
    {0x9ABE14CD44753B52, 0xC4926A9672793542}, /* 5**-24 */
    {0xC16D9A0095928A27, 0x75B7053C0F178293}, /* 5**-23 */
    {0xF1C90080BAF72CB1, 0x5324C68B12DD6338}, /* 5**-22 */
    {0x971DA05074DA7BEE, 0xD3F6FC16EBCA5E03}, /* 5**-21 */
    {0xBCE5086492111AEA, 0x88F4BB1CA6BCF584}, /* 5**-20 */
    {0xEC1E4A7DB69561A5, 0x2B31E9E3D06C32E5}, /* 5**-19 */
    {0x9392EE8E921D5D07, 0x3AFF322E62439FCF}, /* 5**-18 */
    {0xB877AA3236A4B449, 0x09BEFEB9FAD487C2}, /* 5**-17 */
    {0xE69594BEC44DE15B, 0x4C2EBE687989A9B3}, /* 5**-16 */
    {0x901D7CF73AB0ACD9, 0x0F9D37014BF60A10}, /* 5**-15 */
    {0xB424DC35095CD80F, 0x538484C19EF38C94}, /* 5**-14 */
    {0xE12E13424BB40E13, 0x2865A5F206B06FB9}, /* 5**-13 */
    {0x8CBCCC096F5088CB, 0xF93F87B7442E45D3}, /* 5**-12 */
    {0xAFEBFF0BCB24AAFE, 0xF78F69A51539D748}, /* 5**-11 */
    {0xDBE6FECEBDEDD5BE, 0xB573440E5A884D1B}, /* 5**-10 */
    {0x89705F4136B4A597, 0x31680A88F8953030}, /* 5**-9 */
    {0xABCC77118461CEFC, 0xFDC20D2B36BA7C3D}, /* 5**-8 */
    {0xD6BF94D5E57A42BC, 0x3D32907604691B4C}, /* 5**-7 */
    {0x8637BD05AF6C69B5, 0xA63F9A49C2C1B10F}, /* 5**-6 */
    {0xA7C5AC471B478423, 0x0FCF80DC33721D53}, /* 5**-5 */
    {0xD1B71758E219652B, 0xD3C36113404EA4A8}, /* 5**-4 */
    {0x83126E978D4FDF3B, 0x645A1CAC083126E9}, /* 5**-3 */
    {0xA3D70A3D70A3D70A, 0x3D70A3D70A3D70A3}, /* 5**-2 */
    {0xCCCCCCCCCCCCCCCC, 0xCCCCCCCCCCCCCCCC}, /* 5**-1 */
    {0x8000000000000000, 0x0000000000000000}, /* 5**0 */
    {0xA000000000000000, 0x0000000000000000}, /* 5**1 */
    {0xC800000000000000, 0x0000000000000000}, /* 5**2 */
    {0xFA00000000000000, 0x0000000000000000}, /* 5**3 */
    {0x9C40000000000000, 0x0000000000000000}, /* 5**4 */
    {0xC350000000000000, 0x0000000000000000}, /* 5**5 */
    {0xF424000000000000, 0x0000000000000000}, /* 5**6 */
    {0x9896800000000000, 0x0000000000000000}, /* 5**7 */
    {0xBEBC200000000000, 0x0000000000000000}, /* 5**8 */
    {0xEE6B280000000000, 0x0000000000000000}, /* 5**9 */
    {0x9502F90000000000, 0x0000000000000000}, /* 5**10 */
    {0xBA43B74000000000, 0x0000000000000000}, /* 5**11 */
    {0xE8D4A51000000000, 0x0000000000000000}, /* 5**12 */
    {0x9184E72A00000000, 0x0000000000000000}, /* 5**13 */
    {0xB5E620F480000000, 0x0000000000000000}, /* 5**14 */
    {0xE35FA931A0000000, 0x0000000000000000}, /* 5**15 */
    {0x8E1BC9BF04000000, 0x0000000000000000}, /* 5**16 */
    {0xB1A2BC2EC5000000, 0x0000000000000000}, /* 5**17 */
    {0xDE0B6B3A76400000, 0x0000000000000000}, /* 5**18 */
    {0x8AC7230489E80000, 0x0000000000000000}, /* 5**19 */
    {0xAD78EBC5AC620000, 0x0000000000000000}, /* 5**20 */
    {0xD8D726B7177A8000, 0x0000000000000000}, /* 5**21 */
    {0x878678326EAC9000, 0x0000000000000000}, /* 5**22 */
    {0xA968163F0A57B400, 0x0000000000000000}, /* 5**23 */
    {0xD3C21BCECCEDA100, 0x0000000000000000}, /* 5**24 */
    {0x84595161401484A0, 0x0000000000000000}, /* 5**25 */
    {0xA56FA5B99019A5C8, 0x0000000000000000}, /* 5**26 */
    {0xCECB8F27F4200F3A, 0x0000000000000000}, /* 5**27 */
    {0x813F3978F8940984, 0x4000000000000000}, /* 5**28 */
    {0xA18F07D736B90BE5, 0x5000000000000000}, /* 5**29 */
    {0xC9F2C9CD04674EDE, 0xA400000000000000}, /* 5**30 */
    {0xFC6F7C4045812296, 0x4D00000000000000}, /* 5**31 */
    {0x9DC5ADA82B70B59D, 0xF020000000000000}, /* 5**32 */
};

/* floor(q * log2(10)), exact for |q| < 1650, without shifting a negative number */
static int floor_log2_pow10(int q) { return q >= 0 ? (217706 * q) >> 16 : -((217706 * -q + 65535) >> 16); }

/* The 64 high bits of a * b, and the low ones in *lo */
static uint64_t mul_high(uint64_t a, uint64_t b, uint64_t *lo) {
    unsigned __int128 x = (unsigned __int128)a * b;
    *lo = (uint64_t)x;
    return (uint64_t)(x >> 64);
}

/* w * 10**q correctly rounded: 1 and *out, or 0 where the 128-bit product cannot decide or q is past the table
 * (whose range keeps every w * 10**q within 1e-32..2e51, a normal, finite double) */
static int eisel_lemire(uint64_t w, int q, double *out) {
    if (w == 0 || q < POW5_MIN || q > POW5_MAX) return 0;
    int zeros = __builtin_clzll(w);
    w <<= zeros;
    const uint64_t *p = POW5[q - POW5_MIN];
    uint64_t lo, hi = mul_high(w, p[0], &lo);
    /* the product's bits past the rounding one all ones: what 5**q's low word adds could carry into them */
    if ((hi & 0x1FF) == 0x1FF && lo + w < w) {
        uint64_t y_lo, y_hi = mul_high(w, p[1], &y_lo);
        uint64_t merged_lo = lo + y_hi, merged_hi = hi + (merged_lo < lo);
        /* still all ones, and the truncated rest of 5**q could carry: not provable */
        if ((merged_hi & 0x1FF) == 0x1FF && merged_lo + 1 == 0 && y_lo + w < w) return 0;
        hi = merged_hi;
        lo = merged_lo;
    }
    unsigned top = (unsigned)(hi >> 63);
    uint64_t mantissa = hi >> (top + 9); /* 54 bits: the double's 53 and the rounding bit */
    int exponent = floor_log2_pow10(q) + 64 + 1023 - zeros - (int)(1 ^ top);
    /* exactly halfway to the even double below, as far as the product shows: a tie the slow path rounds */
    if (lo == 0 && (hi & 0x1FF) == 0 && (mantissa & 3) == 1) return 0;
    mantissa = (mantissa + (mantissa & 1)) >> 1;
    if (mantissa >> 53) {
        mantissa >>= 1;
        exponent++;
    }
    uint64_t bits = (uint64_t)exponent << 52 | (mantissa & ((1ULL << 52) - 1));
    memcpy(out, &bits, sizeof bits);
    return 1;
}
#else
/* no 128-bit product: the slow path */
static int eisel_lemire(uint64_t w, int q, double *out) {
    (void)w, (void)q, (void)out;
    return 0;
}
#endif

/* float(cell) for a cell in a float repr's form (sign, digits, point, exponent): 1 and *out, or 0 for any other
 * cell and for one that is not finite (the Python's _finite refuses it), -1 for an error raised. A mantissa and a
 * power of ten that are both exact doubles give the correctly rounded result in one multiplication or division
 * (Clinger's fast path: the bits PyOS_string_to_double gives); any other cell goes to PyOS_string_to_double. */
static int cell_float(const char *p, Py_ssize_t len, double *out) {
    if (len == 0 || len >= MAX_CELL) return 0;
    Py_ssize_t i = 0, digits = 0;
    Decimal d = {0, 1, 0};
    int negative = p[0] == '-';
    if (negative) i++;
    for (; i < len && is_digit(p[i]); i++, digits++) take_digit(&d, p[i]);
    if (i < len && p[i] == '.') {
        for (i++; i < len && is_digit(p[i]); i++, digits++, d.scale++) take_digit(&d, p[i]);
    }
    if (digits == 0) return 0;
    if (i < len && (p[i] == 'e' || p[i] == 'E')) {
        i++;
        int exponent_negative = i < len && p[i] == '-';
        if (i < len && (p[i] == '+' || p[i] == '-')) i++;
        Py_ssize_t exponent_digits = 0, exponent = 0;
        for (; i < len && is_digit(p[i]); i++, exponent_digits++) {
            if (exponent < 1000) exponent = exponent * 10 + (p[i] - '0');
        }
        if (exponent_digits == 0) return 0;
        d.scale += exponent_negative ? exponent : -exponent;
    }
    if (i != len) return 0;
    if (FAST_PATH && d.exact && d.mantissa <= EXACT_MANTISSA && d.scale >= -22 && d.scale <= 22) {
        double x = (double)d.mantissa;
        x = d.scale >= 0 ? x / EXACT_TENS[d.scale] : x * EXACT_TENS[-d.scale];
        *out = negative ? -x : x;
        return 1;
    }
    double x;
    if (d.exact && eisel_lemire(d.mantissa, (int)-d.scale, &x)) { /* |scale| < 10100 */
        *out = negative ? -x : x;
        return 1;
    }
    char text[MAX_CELL];
    memcpy(text, p, (size_t)len);
    text[len] = '\0';
    char *end = NULL;
    x = PyOS_string_to_double(text, &end, NULL); /* what float() calls: overflow gives an infinity */
    if (x == -1.0 && PyErr_Occurred()) {
        if (!PyErr_ExceptionMatches(PyExc_ValueError)) return -1;
        PyErr_Clear();
        return 0;
    }
    if (end != text + len || !isfinite(x)) return 0;
    *out = x;
    return 1;
}

/* int(cell) for a decimal integer of at most 12 characters within lo..hi (the Python's _int): 1 and *out, else 0 */
static int cell_int(const char *p, Py_ssize_t len, long long lo, long long hi, long long *out) {
    if (len == 0 || len > 12) return 0;
    Py_ssize_t i = p[0] == '-' ? 1 : 0;
    if (i == len) return 0;
    long long x = 0;
    for (; i < len; i++) {
        if (!is_digit(p[i])) return 0;
        x = x * 10 + (p[i] - '0');
    }
    if (p[0] == '-') x = -x;
    if (x < lo || x > hi) return 0;
    *out = x;
    return 1;
}

/* An optional number cell (None in the Python for an empty cell or a column the log lacks): 1 with *out, 2 for
 * none, 0 for a cell that is not a finite number, -1 for an error */
static int optional_float(const Cells *c, Py_ssize_t i, double *out) {
    if (i < 0 || c->len[i] == 0) return 2;
    return cell_float(c->start[i], c->len[i], out);
}

/* Splits [p, end) at its commas: 1, or 0 for a line with another number of fields or a byte the careful reading
 * would treat otherwise (a quote: csv's quoting; a control byte or one that is not ASCII) */
static int split_line(const char *p, const char *end, Py_ssize_t n_columns, Cells *c) {
    Py_ssize_t k = 0;
    c->start[0] = p;
    for (const char *q = p; q < end; q++) {
        unsigned char b = (unsigned char)*q;
        if (b == ',') {
            c->len[k] = q - c->start[k];
            if (++k >= n_columns) return 0;
            c->start[k] = q + 1;
        } else if (b < 0x20 || b > 0x7e || b == '"') {
            return 0;
        }
    }
    c->len[k] = end - c->start[k];
    return k + 1 == n_columns;
}

static int cell_is(const Cells *c, Py_ssize_t i, const char *text) {
    size_t n = strlen(text);
    return (size_t)c->len[i] == n && memcmp(c->start[i], text, n) == 0;
}

/* What parse builds, as it builds it */
typedef struct {
    char *codes;
    double *times;
    ImuRecord *imu;
    CmdRecord *cmd;
    Py_ssize_t n, n_imu, n_cmd;
    PyObject *states;  /* list of str */
    PyObject *others;  /* list of str: the status and event rows' lines */
} Chunk;

static void chunk_free(Chunk *k) {
    PyMem_Free(k->codes);
    PyMem_Free(k->times);
    PyMem_Free(k->imu);
    PyMem_Free(k->cmd);
    Py_XDECREF(k->states);
    Py_XDECREF(k->others);
}

static int read_imu(const Cells *c, const Layout *L, ImuRecord *r) {
    long long seq, t_us, count;
    if (!cell_int(c->start[L->seq], c->len[L->seq], 0, 0xFF, &seq)
        || !cell_int(c->start[L->board_us], c->len[L->board_us], 0, 0xFFFFFFFFLL, &t_us)) return 0;
    r->seq = (int32_t)seq;
    r->t_us = (uint32_t)t_us;
    for (int i = 0; i < 6; i++) {
        Py_ssize_t j = L->counts[i];
        if (!cell_int(c->start[j], c->len[j], -32768, 32767, &count)) return 0;
        r->counts[i] = (int32_t)count;
    }
    return 1;
}

/* The index of the cell's text in the chunk's states, added if new: -1 for an error, -2 for too many */
static Py_ssize_t state_index(PyObject *states, const char *p, Py_ssize_t len) {
    Py_ssize_t n = PyList_GET_SIZE(states);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *s = PyList_GET_ITEM(states, i);
        if (PyUnicode_GET_LENGTH(s) == len && memcmp(PyUnicode_1BYTE_DATA(s), p, (size_t)len) == 0) return i;
    }
    if (n >= MAX_STATES) return -2;
    PyObject *s = PyUnicode_DecodeASCII(p, len, NULL);
    if (s == NULL) return -1;
    int failed = PyList_Append(states, s);
    Py_DECREF(s);
    return failed ? -1 : n;
}

/* 1 and the record, 0 for a cell the careful reading faults (or that this one leaves to it), -1 for an error */
static int read_cmd(const Cells *c, const Layout *L, PyObject *states, CmdRecord *r) {
    int got;
    r->has = 0;
    if ((got = cell_float(c->start[L->port], c->len[L->port], &r->port)) != 1) return got;
    if ((got = cell_float(c->start[L->stbd], c->len[L->stbd], &r->stbd)) != 1) return got;
    const Py_ssize_t optional[4] = {L->roll, L->rate, L->sp, L->excite};
    double *values[4] = {&r->roll, &r->rate, &r->sp, &r->excite};
    const uint32_t flags[4] = {HAS_ROLL, HAS_RATE, HAS_SP, HAS_EXCITE};
    for (int i = 0; i < 4; i++) {
        got = optional_float(c, optional[i], values[i]);
        if (got == 1) r->has |= flags[i];
        else if (got != 2) return got;
    }
    /* a pose when the log has its three columns and the first is filled: then all three must be numbers */
    if (L->pose[0] >= 0 && L->pose[1] >= 0 && L->pose[2] >= 0 && c->len[L->pose[0]] > 0) {
        double *pose[3] = {&r->x, &r->y, &r->heading};
        for (int i = 0; i < 3; i++) {
            if ((got = cell_float(c->start[L->pose[i]], c->len[L->pose[i]], pose[i])) != 1) return got;
        }
        r->has |= HAS_POSE;
    }
    Py_ssize_t s = L->state >= 0 ? state_index(states, c->start[L->state], c->len[L->state])
                                 : state_index(states, "", 0);
    if (s == -2) return 0;
    if (s < 0) return -1;
    r->state = (uint32_t)s;
    return 1;
}

/* One line (without its line end) into the chunk: 1, 0 for a line the Python must read, -1 for an error */
static int read_line(const char *p, const char *end, const Layout *L, Chunk *k) {
    Cells c;
    if (!split_line(p, end, L->n_columns, &c)) return 0;
    double t, truth = 0.0;
    int got = cell_float(c.start[L->t], c.len[L->t], &t);
    if (got != 1) return got;
    int has_truth = (got = optional_float(&c, L->truth, &truth)) == 1;
    if (got != 1 && got != 2) return got;
    Py_ssize_t row = k->n;
    k->times[row] = t;
    if (cell_is(&c, L->kind, "imu")) {
        ImuRecord *r = &k->imu[k->n_imu];
        if (!read_imu(&c, L, r)) return 0;
        r->truth = truth;
        r->has_truth = has_truth;
        k->codes[row] = IMU;
        k->n_imu++;
    } else if (cell_is(&c, L->kind, "cmd")) {
        CmdRecord *r = &k->cmd[k->n_cmd];
        if ((got = read_cmd(&c, L, k->states, r)) != 1) return got;
        r->truth = truth;
        if (has_truth) r->has |= HAS_TRUTH;
        k->codes[row] = CMD;
        k->n_cmd++;
    } else if (cell_is(&c, L->kind, "status") || cell_is(&c, L->kind, "event")) {
        /* a frame to decode or an event's text: the Python reads these few rows */
        PyObject *line = PyUnicode_DecodeASCII(p, end - p, NULL);
        if (line == NULL) return -1;
        got = PyList_Append(k->others, line);
        Py_DECREF(line);
        if (got) return -1;
        k->codes[row] = OTHER;
    } else {
        return 0; /* a HELLO (its verdict depends on the one before), or a kind hpsctl does not write */
    }
    k->n++;
    return 1;
}

static Py_ssize_t count_lines(const char *p, const char *end) {
    Py_ssize_t n = 0;
    for (const char *q = p; q < end && (q = memchr(q, '\n', (size_t)(end - q))) != NULL; q++) n++;
    return n + (end > p && end[-1] != '\n');
}

static int lone_cr(const char *p, const char *end) {
    for (const char *q = p; q < end && (q = memchr(q, '\r', (size_t)(end - q))) != NULL; q++) {
        if (q + 1 >= end || q[1] != '\n') return 1;
    }
    return 0;
}

static int span(Py_buffer *buf, Py_ssize_t start, Py_ssize_t end) {
    if (start < 0 || end < start || end > buf->len) {
        PyErr_SetString(PyExc_ValueError, "start and end must lie within the buffer");
        return -1;
    }
    return 0;
}

static PyObject *chunk_tuple(Chunk *k) {
    PyObject *codes = PyBytes_FromStringAndSize(k->codes, k->n);
    PyObject *times = PyBytes_FromStringAndSize((char *)k->times, k->n * (Py_ssize_t)sizeof(double));
    PyObject *imu = PyBytes_FromStringAndSize((char *)k->imu, k->n_imu * (Py_ssize_t)sizeof(ImuRecord));
    PyObject *cmd = PyBytes_FromStringAndSize((char *)k->cmd, k->n_cmd * (Py_ssize_t)sizeof(CmdRecord));
    PyObject *n = PyLong_FromSsize_t(k->n), *out = NULL;
    if (n != NULL && codes != NULL && times != NULL && imu != NULL && cmd != NULL) {
        out = PyTuple_Pack(7, n, codes, times, imu, cmd, k->states, k->others);
    }
    Py_XDECREF(n);
    Py_XDECREF(codes);
    Py_XDECREF(times);
    Py_XDECREF(imu);
    Py_XDECREF(cmd);
    return out;
}

static PyObject *parse(PyObject *self, PyObject *args) {
    Py_buffer buf;
    Py_ssize_t start, end;
    PyObject *layout;
    if (!PyArg_ParseTuple(args, "y*nnO", &buf, &start, &end, &layout)) return NULL;
    Layout L;
    Chunk k = {0};
    PyObject *out = NULL;
    if (span(&buf, start, end) < 0 || read_layout(layout, &L) < 0) goto done;
    const char *p = (const char *)buf.buf + start, *stop = (const char *)buf.buf + end;
    if (lone_cr(p, stop)) {
        out = PyLong_FromLong(LONE_CR);
        goto done;
    }
    Py_ssize_t lines = count_lines(p, stop);
    k.codes = PyMem_Malloc((size_t)lines + 1);
    k.times = PyMem_Malloc(((size_t)lines + 1) * sizeof(double));
    /* zeroed: a record's padding and the fields its `has` bits leave unset cross to the replaying process as
       bytes, which are then the same in every run (and no uninitialised memory is written to a pipe) */
    k.imu = PyMem_Calloc((size_t)lines + 1, sizeof(ImuRecord));
    k.cmd = PyMem_Calloc((size_t)lines + 1, sizeof(CmdRecord));
    k.states = PyList_New(0);
    k.others = PyList_New(0);
    if (k.codes == NULL || k.times == NULL || k.imu == NULL || k.cmd == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    if (k.states == NULL || k.others == NULL) goto done;
    while (p < stop) {
        const char *newline = memchr(p, '\n', (size_t)(stop - p));
        const char *line_end = newline != NULL ? newline : stop;
        const char *cells_end = line_end > p && line_end[-1] == '\r' ? line_end - 1 : line_end;
        int got = read_line(p, cells_end, &L, &k);
        if (got < 0) goto done;
        if (got == 0) {
            out = PyLong_FromLong(ODD);
            goto done;
        }
        p = newline != NULL ? newline + 1 : stop;
    }
    out = chunk_tuple(&k);
done:
    chunk_free(&k);
    PyBuffer_Release(&buf);
    return out;
}

/* The end of the `lines`-th line from `start`: the offset after its newline, or -1 where the buffer holds fewer */
static PyObject *chunk_end(PyObject *self, PyObject *args) {
    Py_buffer buf;
    Py_ssize_t start, lines;
    if (!PyArg_ParseTuple(args, "y*nn", &buf, &start, &lines)) return NULL;
    if (span(&buf, start, buf.len) < 0) {
        PyBuffer_Release(&buf);
        return NULL;
    }
    const char *p = (const char *)buf.buf + start, *end = (const char *)buf.buf + buf.len;
    Py_ssize_t found = -1;
    for (Py_ssize_t n = 0; n < lines; n++) {
        const char *q = p < end ? memchr(p, '\n', (size_t)(end - p)) : NULL;
        if (q == NULL) break;
        p = q + 1;
        if (n + 1 == lines) found = p - (const char *)buf.buf;
    }
    PyBuffer_Release(&buf);
    return PyLong_FromSsize_t(found);
}

/* A parsed chunk's parts, checked against each other */
typedef struct {
    Py_ssize_t n, n_imu, n_cmd;
    const char *codes;
    const double *times;
    const ImuRecord *imu;
    const CmdRecord *cmd;
    PyObject *states, *others;
} View;

static int view(PyObject *chunk, View *v) {
    if (!PyTuple_Check(chunk) || PyTuple_GET_SIZE(chunk) != 7) goto bad;
    PyObject *parts[7];
    for (int i = 0; i < 7; i++) parts[i] = PyTuple_GET_ITEM(chunk, i);
    if (!PyLong_Check(parts[0]) || !PyBytes_Check(parts[1]) || !PyBytes_Check(parts[2]) || !PyBytes_Check(parts[3])
        || !PyBytes_Check(parts[4]) || !PyList_Check(parts[5]) || !PyList_Check(parts[6])) goto bad;
    v->n = PyLong_AsSsize_t(parts[0]);
    if (v->n == -1 && PyErr_Occurred()) return -1;
    v->codes = PyBytes_AS_STRING(parts[1]);
    v->times = (const double *)PyBytes_AS_STRING(parts[2]);
    v->imu = (const ImuRecord *)PyBytes_AS_STRING(parts[3]);
    v->cmd = (const CmdRecord *)PyBytes_AS_STRING(parts[4]);
    v->n_imu = PyBytes_GET_SIZE(parts[3]) / (Py_ssize_t)sizeof(ImuRecord);
    v->n_cmd = PyBytes_GET_SIZE(parts[4]) / (Py_ssize_t)sizeof(CmdRecord);
    v->states = parts[5];
    v->others = parts[6];
    if (PyBytes_GET_SIZE(parts[1]) != v->n || PyBytes_GET_SIZE(parts[2]) != v->n * (Py_ssize_t)sizeof(double)
        || PyBytes_GET_SIZE(parts[3]) % (Py_ssize_t)sizeof(ImuRecord) != 0
        || PyBytes_GET_SIZE(parts[4]) % (Py_ssize_t)sizeof(CmdRecord) != 0) goto bad;
    Py_ssize_t counted[3] = {0};
    for (Py_ssize_t i = 0; i < v->n; i++) {
        unsigned char code = (unsigned char)v->codes[i];
        if (code > OTHER) goto bad;
        counted[code]++;
    }
    if (counted[IMU] != v->n_imu || counted[CMD] != v->n_cmd
        || counted[OTHER] != PyList_GET_SIZE(v->others)) goto bad;
    for (Py_ssize_t i = 0; i < v->n_cmd; i++) {
        if ((Py_ssize_t)v->cmd[i].state >= PyList_GET_SIZE(v->states)) goto bad;
    }
    return 0;
bad:
    PyErr_SetString(PyExc_ValueError, "not a chunk that parse made");
    return -1;
}

/* Order checks a run of rows in a chunk goes through (the state RowOrder.push_run keeps) */
typedef struct {
    double last_cmd_t;
    int any_cmd, have_us;
    uint32_t last_us;
} Order;

static int command_forward(Order *o, double t) {
    if (!(t > o->last_cmd_t)) return 0; /* the first against the last let through, then strictly increasing */
    o->last_cmd_t = t;
    o->any_cmd = 1;
    return 1;
}

static int board_forward(Order *o, uint32_t t_us) {
    if (o->have_us) {
        uint32_t ahead = t_us - o->last_us; /* mod 2**32, as the Python's & 0xFFFFFFFF */
        if (ahead == 0 || ahead >= 0x80000000u) return 0;
    }
    o->last_us = t_us;
    o->have_us = 1;
    return 1;
}

/* RowOrder.push_run's test of a parsed chunk after the held row: (last_t, last_cmd_t, last_t_us) after the held
 * row and every row of the chunk but its last go through (-1: no sample's board time yet), or None when they
 * are not all in time order, each once, as the live loop wrote them */
static PyObject *in_order(PyObject *self, PyObject *args) {
    PyObject *chunk;
    double held_t, last_t, last_cmd_t;
    int held_kind;
    long long held_t_us, last_t_us;
    if (!PyArg_ParseTuple(args, "OdiLddL", &chunk, &held_t, &held_kind, &held_t_us, &last_t, &last_cmd_t,
                          &last_t_us)) return NULL;
    View v;
    if (view(chunk, &v) < 0) return NULL;
    if (v.n < 1) Py_RETURN_NONE;
    double previous = held_t;
    for (Py_ssize_t i = 0; i < v.n; i++) {
        if (!(previous <= v.times[i])) Py_RETURN_NONE;
        previous = v.times[i];
    }
    Order o = {last_cmd_t, 0, last_t_us >= 0, (uint32_t)last_t_us};
    if ((held_kind == CMD && !command_forward(&o, held_t))
        || (held_kind == IMU && !board_forward(&o, (uint32_t)held_t_us))) Py_RETURN_NONE;
    Py_ssize_t imu_i = 0;
    for (Py_ssize_t i = 0; i + 1 < v.n; i++) {
        char code = v.codes[i];
        if (code == CMD && !command_forward(&o, v.times[i])) Py_RETURN_NONE;
        if (code == IMU && !board_forward(&o, v.imu[imu_i++].t_us)) Py_RETURN_NONE;
    }
    double before_last = v.n >= 2 ? v.times[v.n - 2] : held_t;
    return Py_BuildValue("(ddL)", before_last > last_t ? before_last : last_t, o.any_cmd ? o.last_cmd_t : last_cmd_t,
                         o.have_us ? (long long)o.last_us : -1LL);
}

/* A NamedTuple of `n` fields made as tuple.__new__ makes one, its fields set by the caller; untracked by the
 * cyclic collector once filled (its fields are numbers, text, None and such tuples: it can hold no cycle) */
static PyObject *new_record(PyTypeObject *type, Py_ssize_t n) { return type->tp_alloc(type, n); }

static PyObject *number_or_none(uint32_t has, uint32_t flag, double x) {
    if (has & flag) return PyFloat_FromDouble(x);
    Py_RETURN_NONE;
}

static PyObject *filled(PyObject *record) {
    Py_ssize_t n = PyTuple_GET_SIZE(record);
    for (Py_ssize_t i = 0; i < n; i++) {
        if (PyTuple_GET_ITEM(record, i) == NULL) {
            Py_DECREF(record);
            return NULL;
        }
    }
    PyObject_GC_UnTrack(record);
    return record;
}

static PyObject *imu_row(double t, const ImuRecord *r) {
    PyObject *sample = new_record(imu_sample_type, 8);
    if (sample == NULL) return NULL;
    PyTuple_SET_ITEM(sample, 0, PyLong_FromLong(r->seq));
    PyTuple_SET_ITEM(sample, 1, PyLong_FromUnsignedLong(r->t_us));
    for (int i = 0; i < 6; i++) PyTuple_SET_ITEM(sample, 2 + i, PyLong_FromLong(r->counts[i]));
    if ((sample = filled(sample)) == NULL) return NULL;
    PyObject *row = new_record(imu_row_type, 3);
    if (row == NULL) {
        Py_DECREF(sample);
        return NULL;
    }
    PyTuple_SET_ITEM(row, 0, PyFloat_FromDouble(t));
    PyTuple_SET_ITEM(row, 1, sample);
    PyTuple_SET_ITEM(row, 2, number_or_none(r->has_truth ? HAS_TRUTH : 0, HAS_TRUTH, r->truth));
    return filled(row);
}

static PyObject *pose_or_none(const CmdRecord *r) {
    if (!(r->has & HAS_POSE)) Py_RETURN_NONE;
    PyObject *pose = new_record(pose_type, 3);
    if (pose == NULL) return NULL;
    PyTuple_SET_ITEM(pose, 0, PyFloat_FromDouble(r->x));
    PyTuple_SET_ITEM(pose, 1, PyFloat_FromDouble(r->y));
    PyTuple_SET_ITEM(pose, 2, PyFloat_FromDouble(r->heading));
    return filled(pose);
}

static PyObject *cmd_row(double t, const CmdRecord *r, PyObject *states) {
    PyObject *row = new_record(cmd_row_type, 10);
    if (row == NULL) return NULL;
    PyObject *state = PyList_GET_ITEM(states, r->state);
    Py_INCREF(state);
    PyTuple_SET_ITEM(row, 0, PyFloat_FromDouble(t));
    PyTuple_SET_ITEM(row, 1, PyFloat_FromDouble(r->port));
    PyTuple_SET_ITEM(row, 2, PyFloat_FromDouble(r->stbd));
    PyTuple_SET_ITEM(row, 3, number_or_none(r->has, HAS_ROLL, r->roll));
    PyTuple_SET_ITEM(row, 4, number_or_none(r->has, HAS_RATE, r->rate));
    PyTuple_SET_ITEM(row, 5, number_or_none(r->has, HAS_SP, r->sp));
    PyTuple_SET_ITEM(row, 6, state);
    PyTuple_SET_ITEM(row, 7, number_or_none(r->has, HAS_TRUTH, r->truth));
    PyTuple_SET_ITEM(row, 8, pose_or_none(r));
    PyTuple_SET_ITEM(row, 9, number_or_none(r->has, HAS_EXCITE, r->excite));
    return filled(row);
}

/* The typed rows start..stop of a parsed chunk whose status and event lines the Python has replaced by their
 * rows, in file order */
static PyObject *rows(PyObject *self, PyObject *args) {
    PyObject *chunk;
    Py_ssize_t start, stop;
    if (!PyArg_ParseTuple(args, "Onn", &chunk, &start, &stop)) return NULL;
    if (imu_row_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "setup() first: the row types");
        return NULL;
    }
    View v;
    if (view(chunk, &v) < 0) return NULL;
    if (start < 0 || stop < start || stop > v.n) {
        PyErr_SetString(PyExc_ValueError, "start and stop must lie within the chunk");
        return NULL;
    }
    Py_ssize_t at[3] = {0};
    for (Py_ssize_t i = 0; i < start; i++) at[(unsigned char)v.codes[i]]++;
    Py_ssize_t other = at[OTHER];
    PyObject *out = PyList_New(stop - start);
    if (out == NULL) return NULL;
    for (Py_ssize_t i = start; i < stop; i++) {
        char code = v.codes[i];
        PyObject *row;
        if (code == IMU) {
            row = imu_row(v.times[i], &v.imu[at[IMU]++]);
        } else if (code == CMD) {
            row = cmd_row(v.times[i], &v.cmd[at[CMD]++], v.states);
        } else {
            row = PyList_GET_ITEM(v.others, other++);
            Py_INCREF(row);
        }
        if (row == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i - start, row);
    }
    return out;
}

static int plain_record(PyObject *type) {
    if (!PyType_Check(type) || !PyType_IsSubtype((PyTypeObject *)type, &PyTuple_Type)) return 0;
    PyTypeObject *t = (PyTypeObject *)type;
    return t->tp_basicsize == PyTuple_Type.tp_basicsize && t->tp_itemsize == PyTuple_Type.tp_itemsize
           && t->tp_dictoffset == 0;
}

/* The row types `rows` makes: ImuRow, ImuSample, CmdRow and Pose (reader.py passes them once) */
static PyObject *setup(PyObject *self, PyObject *args) {
    PyObject *types[4];
    if (!PyArg_ParseTuple(args, "OOOO", &types[0], &types[1], &types[2], &types[3])) return NULL;
    for (int i = 0; i < 4; i++) {
        if (!plain_record(types[i])) {
            PyErr_SetString(PyExc_TypeError, "the row types are NamedTuples (tuple subclasses without a __dict__)");
            return NULL;
        }
    }
    PyTypeObject **slots[4] = {&imu_row_type, &imu_sample_type, &cmd_row_type, &pose_type};
    for (int i = 0; i < 4; i++) {
        Py_INCREF(types[i]);
        Py_XSETREF(*slots[i], (PyTypeObject *)types[i]);
    }
    Py_RETURN_NONE;
}

/* The fast path's table entry for 5**q as (high, low) words, or None outside it or without it: for the test that
 * recomputes the table */
static PyObject *pow5_entry(PyObject *self, PyObject *args) {
    int q;
    if (!PyArg_ParseTuple(args, "i", &q)) return NULL;
#ifdef __SIZEOF_INT128__
    if (q >= POW5_MIN && q <= POW5_MAX) {
        const uint64_t *p = POW5[q - POW5_MIN];
        return Py_BuildValue("(KK)", (unsigned long long)p[0], (unsigned long long)p[1]);
    }
#endif
    Py_RETURN_NONE;
}

static PyMethodDef reader_methods[] = {
    {"_pow5_entry", pow5_entry, METH_VARARGS, "_pow5_entry(q): the fast path's 5**q as (high, low), or None"},
    {"parse", parse, METH_VARARGS, "parse(buf, start, end, layout): a chunk's columns, or ODD or LONE_CR"},
    {"chunk_end", chunk_end, METH_VARARGS, "chunk_end(buf, start, lines): the offset after that many lines, or -1"},
    {"in_order", in_order, METH_VARARGS, "in_order(chunk, held_t, held_kind, held_t_us, last_t, last_cmd_t, "
                                         "last_t_us): RowOrder's state after the chunk, or None"},
    {"rows", rows, METH_VARARGS, "rows(chunk, start, stop): the chunk's typed rows start..stop"},
    {"setup", setup, METH_VARARGS, "setup(ImuRow, ImuSample, CmdRow, Pose): the types rows() makes"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef reader_module = {
    PyModuleDef_HEAD_INIT, "hpsctl.log._reader", "The log reader's chunks, compiled", -1, reader_methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__reader(void) {
    PyObject *mod = PyModule_Create(&reader_module);
    if (mod == NULL) return NULL;
    if (PyModule_AddIntConstant(mod, "API", API) < 0 || PyModule_AddIntConstant(mod, "ODD", ODD) < 0
        || PyModule_AddIntConstant(mod, "LONE_CR", LONE_CR) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
