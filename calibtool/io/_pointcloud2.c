/* Single-pass sensor_msgs/PointCloud2 gathering for calibtool.io.pointcloud2.
 *
 * numpy reads a point layout one field at a time: every field, the finiteness test, the
 * compaction and the stamp conversion are passes of their own over the message. gather() reads
 * each point once: it tests x, y, z, writes the fields of finite points to the front of the
 * outputs (xyz float32, intensity float32, stamps int64 ns) and reports the time range over all
 * points, from which the caller checks its guess of whether times are absolute. The rules are
 * those of the numpy path in pointcloud2.py; the tests compare the two on random layouts.
 *
 * Optional: when this cannot be compiled, calibtool decodes with numpy alone.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define NS_PER_S 1000000000LL
/* How far ahead of the point being read its cache lines are requested. */
#ifndef PREFETCH_BYTES
#define PREFETCH_BYTES 2048
#endif

#if defined(_MSC_VER)
#include <stdlib.h>
#define bswap16 _byteswap_ushort
#define bswap32 _byteswap_ulong
#define bswap64 _byteswap_uint64
#define prefetch(p) ((void)(p))
#define ALWAYS_INLINE __forceinline
#else
#define bswap16 __builtin_bswap16
#define bswap32 __builtin_bswap32
#define bswap64 __builtin_bswap64
#define prefetch(p) __builtin_prefetch((p), 0, 3)
#define ALWAYS_INLINE inline __attribute__((always_inline))
#endif

/* sensor_msgs/PointField datatypes */
enum { INT8 = 1, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 };

static const int type_size[9] = {0, 1, 1, 2, 2, 4, 4, 4, 8};

typedef struct {
    Py_ssize_t offset;
    int type; /* 0: absent */
} Field;

static inline uint16_t load16(const unsigned char *p, int swap) {
    uint16_t v;
    memcpy(&v, p, 2);
    return swap ? bswap16(v) : v;
}

static inline uint32_t load32(const unsigned char *p, int swap) {
    uint32_t v;
    memcpy(&v, p, 4);
    return swap ? bswap32(v) : v;
}

static inline uint64_t load64(const unsigned char *p, int swap) {
    uint64_t v;
    memcpy(&v, p, 8);
    return swap ? bswap64(v) : v;
}

static inline double read_double(const unsigned char *p, int type, int swap) {
    switch (type) {
    case INT8: return (double)(int8_t)p[0];
    case UINT8: return (double)p[0];
    case INT16: return (double)(int16_t)load16(p, swap);
    case UINT16: return (double)load16(p, swap);
    case INT32: return (double)(int32_t)load32(p, swap);
    case UINT32: return (double)load32(p, swap);
    case FLOAT32: {
        uint32_t u = load32(p, swap);
        float f;
        memcpy(&f, &u, 4);
        return (double)f;
    }
    default: {
        uint64_t u = load64(p, swap);
        double d;
        memcpy(&d, &u, 8);
        return d;
    }
    }
}

/* (float)(double)v is v rounded once: every PointField integer type and float32 fit a double exactly */
static inline float read_float(const unsigned char *p, int type, int swap) {
    return (float)read_double(p, type, swap);
}

static inline int64_t read_int(const unsigned char *p, int type, int swap) {
    switch (type) {
    case INT8: return (int8_t)p[0];
    case UINT8: return p[0];
    case INT16: return (int16_t)load16(p, swap);
    case UINT16: return load16(p, swap);
    case INT32: return (int32_t)load32(p, swap);
    case UINT32: return load32(p, swap);
    default: return (int64_t)load64(p, swap); /* not reached: integer time fields are 1 to 6 */
    }
}

/* Round half to even, as np.rint: adding 1.5 * 2^52 leaves an integer in a double of magnitude
 * below 2^51 (nanoseconds of offsets under 10^6 s, the most an offset may be). Inline, unlike rint()
 * on a baseline x86-64 build; IEEE semantics (no -ffast-math) keep the two additions apart. */
static inline int64_t round_even(double v) {
    const double shifted = v + 6755399441055744.0;
    return (int64_t)(shifted - 6755399441055744.0);
}

/* floor() for |s| < 2^63, inline */
static inline double floor_s(double s) {
    const double t = (double)(int64_t)s;
    return t > s ? t - 1.0 : t;
}

typedef struct {
    Py_ssize_t kept;
    double hi_s;         /* float times: largest |t| in seconds, non-finite counted as 0 */
    int64_t t_min, t_max; /* integer times: range in ns */
} Result;

/* The loop. Inlined into gather() once with constant types for the common native layout (so the
 * type switches fold away) and once with the types as read from the message. */
static ALWAYS_INLINE void run(
    const unsigned char *data, Py_ssize_t height, Py_ssize_t width, Py_ssize_t step,
    Py_ssize_t row_step, int swap, Field x, Field y, Field z, Field in, Field ta, Field tb,
    int64_t stamp_ns, int absolute, float *xyz, float *intensity, int64_t *stamps, Result *res) {
    const int n_time = ta.type ? (tb.type ? 2 : 1) : 0;
    const int float_time = n_time == 1 && (ta.type == FLOAT32 || ta.type == FLOAT64);
    const int64_t offset_ns = absolute ? 0 : stamp_ns;
    Py_ssize_t kept = 0;
    double hi = 0.0;
    int64_t t_min = INT64_MAX, t_max = INT64_MIN;
    for (Py_ssize_t r = 0; r < height; r++) {
        const unsigned char *pt = data + r * row_step;
        for (Py_ssize_t c = 0; c < width; c++, pt += step) {
            /* a scalar loop keeps few cache misses in flight: ask for the lines ahead */
            prefetch((const void *)((uintptr_t)pt + PREFETCH_BYTES)); /* may lie past the end: a hint */
            const float a = read_float(pt + x.offset, x.type, swap);
            const float b = read_float(pt + y.offset, y.type, swap);
            const float d = read_float(pt + z.offset, z.type, swap);
            float *o = xyz + 3 * kept;
            o[0] = a;
            o[1] = b;
            o[2] = d;
            if (in.type)
                intensity[kept] = read_float(pt + in.offset, in.type, swap);
            if (float_time) {
                double s = read_double(pt + ta.offset, ta.type, swap);
                if (!isfinite(s))
                    s = 0.0;
                const double m = fabs(s);
                hi = m > hi ? m : hi;
                if (absolute) {
                    const double whole = floor_s(s);
                    stamps[kept] = (int64_t)whole * NS_PER_S + round_even((s - whole) * 1e9);
                } else {
                    stamps[kept] = offset_ns + round_even(s * 1e9);
                }
            } else if (n_time) {
                int64_t t = read_int(pt + ta.offset, ta.type, swap);
                if (n_time == 2)
                    t = t * NS_PER_S + read_int(pt + tb.offset, tb.type, swap);
                t_min = t < t_min ? t : t_min;
                t_max = t > t_max ? t : t_max;
                stamps[kept] = t + offset_ns;
            }
            kept += (isfinite(a) != 0) & (isfinite(b) != 0) & (isfinite(d) != 0);
        }
    }
    res->kept = kept;
    res->hi_s = hi;
    res->t_min = t_min;
    res->t_max = t_max;
}

static int field_ok(Field f, Py_ssize_t step, const char *name) {
    if (f.type == 0)
        return 1;
    if (f.type < 0 || f.type > 8 || f.offset < 0 || f.offset > step - type_size[f.type]) {
        PyErr_Format(PyExc_ValueError, "field %s (type %d at offset %zd) does not fit in point_step %zd",
                     name, f.type, f.offset, step);
        return 0;
    }
    return 1;
}

static int out_ok(Py_buffer *buf, Py_ssize_t need, const char *name) {
    if (buf->len < need) {
        PyErr_Format(PyExc_ValueError, "%s holds %zd bytes; %zd needed", name, buf->len, need);
        return 0;
    }
    return 1;
}

PyDoc_STRVAR(gather_doc,
    "gather(data, height, width, point_step, row_step, swap, x_offset, x_type, y_offset, y_type,\n"
    "       z_offset, z_type, i_offset, i_type, ta_offset, ta_type, tb_offset, tb_type,\n"
    "       stamp_ns, absolute, xyz_out, intensity_out, stamps_out) -> (kept, hi_s, t_min, t_max)\n\n"
    "Types are PointField datatypes (0: field absent). Outputs are writable buffers of at least\n"
    "12, 4 and 8 bytes per point (the absent ones may be empty).");

static PyObject *gather(PyObject *self, PyObject *args) {
    Py_buffer data = {0}, xyz = {0}, inten = {0}, stamps = {0};
    Py_ssize_t height, width, step, row_step;
    int swap, absolute;
    Field x, y, z, in, ta, tb;
    long long stamp_ns;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnnnpninininininiLpw*w*w*", &data, &height, &width, &step, &row_step,
                          &swap, &x.offset, &x.type, &y.offset, &y.type, &z.offset, &z.type, &in.offset,
                          &in.type, &ta.offset, &ta.type, &tb.offset, &tb.type, &stamp_ns, &absolute, &xyz,
                          &inten, &stamps))
        return NULL;
    PyObject *out = NULL;
    Py_ssize_t n = 0, need = 0;
    const int xyz_float = (x.type == FLOAT32 || x.type == FLOAT64) && (y.type == FLOAT32 || y.type == FLOAT64) &&
                          (z.type == FLOAT32 || z.type == FLOAT64);
    /* sizes first, so that none of the products below overflows */
    if (height < 0 || width < 0 || step <= 0 || row_step < 0 ||
        (width > 0 && (step > PY_SSIZE_T_MAX / width || height > PY_SSIZE_T_MAX / 12 / width)) ||
        (height > 1 && (row_step < width * step || row_step > (PY_SSIZE_T_MAX - width * step) / (height - 1)))) {
        PyErr_SetString(PyExc_ValueError, "inconsistent height, width, point_step, row_step");
        goto done;
    }
    n = height * width;
    need = n > 0 ? (height - 1) * row_step + width * step : 0;
    if (!xyz_float) {
        PyErr_SetString(PyExc_ValueError, "x, y, z must be FLOAT32 or FLOAT64");
        goto done;
    }
    if (tb.type && (ta.type == FLOAT32 || ta.type == FLOAT64 || tb.type == FLOAT32 || tb.type == FLOAT64)) {
        PyErr_SetString(PyExc_ValueError, "a seconds + nanoseconds time pair must be integer fields");
        goto done;
    }
    if (!field_ok(x, step, "x") || !field_ok(y, step, "y") || !field_ok(z, step, "z") ||
        !field_ok(in, step, "intensity") || !field_ok(ta, step, "time") || !field_ok(tb, step, "time_nsec"))
        goto done;
    if (data.len < need) {
        PyErr_Format(PyExc_ValueError, "data holds %zd bytes; the layout needs %zd", data.len, need);
        goto done;
    }
    if (!out_ok(&xyz, 12 * n, "xyz_out") || !out_ok(&inten, in.type ? 4 * n : 0, "intensity_out") ||
        !out_ok(&stamps, ta.type ? 8 * n : 0, "stamps_out"))
        goto done;
    Result res = {0, 0.0, INT64_MAX, INT64_MIN};
    if (n == 0) {
        out = Py_BuildValue("ndLL", res.kept, res.hi_s, (long long)res.t_min, (long long)res.t_max);
        goto done;
    }
    const unsigned char *p = (const unsigned char *)data.buf;
    float *o_xyz = (float *)xyz.buf, *o_in = (float *)inten.buf;
    int64_t *o_st = (int64_t *)stamps.buf;
    Py_BEGIN_ALLOW_THREADS
    if (!swap && x.type == FLOAT32 && y.type == FLOAT32 && z.type == FLOAT32 &&
        (in.type == 0 || in.type == FLOAT32) && !tb.type) {
        /* the common layouts, with their types as constants */
        const Field x4 = {x.offset, FLOAT32}, y4 = {y.offset, FLOAT32}, z4 = {z.offset, FLOAT32};
        const Field none = {0, 0}, tb0 = {0, 0};
        const Field in4 = {in.offset, FLOAT32};
        if (in.type && ta.type == FLOAT32)
            run(p, height, width, step, row_step, 0, x4, y4, z4, in4, (Field){ta.offset, FLOAT32}, tb0,
                stamp_ns, absolute, o_xyz, o_in, o_st, &res);
        else if (in.type && ta.type == FLOAT64)
            run(p, height, width, step, row_step, 0, x4, y4, z4, in4, (Field){ta.offset, FLOAT64}, tb0,
                stamp_ns, absolute, o_xyz, o_in, o_st, &res);
        else if (in.type && ta.type == UINT32)
            run(p, height, width, step, row_step, 0, x4, y4, z4, in4, (Field){ta.offset, UINT32}, tb0,
                stamp_ns, absolute, o_xyz, o_in, o_st, &res);
        else if (!in.type && !ta.type)
            run(p, height, width, step, row_step, 0, x4, y4, z4, none, none, tb0, stamp_ns, absolute,
                o_xyz, o_in, o_st, &res);
        else
            run(p, height, width, step, row_step, 0, x4, y4, z4, in, ta, tb, stamp_ns, absolute, o_xyz,
                o_in, o_st, &res);
    } else {
        run(p, height, width, step, row_step, swap, x, y, z, in, ta, tb, stamp_ns, absolute, o_xyz, o_in,
            o_st, &res);
    }
    Py_END_ALLOW_THREADS
    out = Py_BuildValue("ndLL", res.kept, res.hi_s, (long long)res.t_min, (long long)res.t_max);
done:
    PyBuffer_Release(&data);
    PyBuffer_Release(&xyz);
    PyBuffer_Release(&inten);
    PyBuffer_Release(&stamps);
    return out;
}

static PyMethodDef methods[] = {
    {"gather", gather, METH_VARARGS, gather_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_pointcloud2", "Single-pass PointCloud2 gathering (see pointcloud2.py).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__pointcloud2(void) { return PyModule_Create(&module); }
