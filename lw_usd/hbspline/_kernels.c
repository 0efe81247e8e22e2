/* Compiled kernel of the batched stencil tessellation (lw_usd.hbspline.tessellate).
 *
 * stencil_surface evaluates the points, unit normals and extents of a block of frames of a
 * doubly periodic surface, given point-major float64 nets (the muscle rig's layout) and the
 * four stencil programs of the tessellation (v basis, v derivative, u basis, u derivative).
 * It performs, element by element, exactly the float32 operations of the numpy path
 * (Tessellation._stencil_batch and normal_scale) in the same order, so both give the same
 * bits: build with floating-point contraction off (no fused multiply-add) and without
 * fast-math. What it saves is memory traffic: the numpy path makes a dozen whole-array passes
 * per frame; here each net row is smoothed along v when the first output row that needs it
 * comes, into a ring of as many rows as the u programs reach (a few: the block's smoothed net
 * never leaves the cache), and each output point is computed from them, in one pass.
 *
 * A program is (period, step, pad0, n_samples, starts int32[period + 1], code int32[3 * m],
 * coef float32[m]): sample j = q * period + r runs the instructions starts[r] .. starts[r+1]-1,
 * each (op, a, b) with a and b indexing the padded CV axis at q * step + a (minus pad0, wrapped
 * onto the net). The ops are those of stencil.stencil_program.
 *
 * csr_matmul is the push-down's sparse product (scipy's sums in scipy's order), and pose_cols
 * the bones' turns of lw_usd.muscles.pose (numpy's float64 operations in numpy's order), both
 * in place of whole-array passes.
 *
 * Licensed under the Apache License, Version 2.0.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* On x86-64 Linux (gcc) the arithmetic is also built for AVX2 and the version picked at load
 * time: the same IEEE operations on wider vectors (contraction stays off; AVX2 has no FMA),
 * so the same bits. */
#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__) && !defined(__clang__)
#define LW_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define LW_CLONES
#endif

/* The most rows of smoothed net the u programs may reach (a cubic stencil reaches 3 or 4). */
#define LW_MAX_WINDOW 64

enum { OP_ADD2 = 0, OP_SUB2 = 1, OP_MUL1 = 2, OP_ADD = 3, OP_SUB = 4, OP_MULADD = 5,
       OP_SCALE = 6 };

typedef struct {
    int period, step, pad0, n_s, n_ins;
    const int *starts, *code;
    const float *coef;
    Py_buffer b_starts, b_code, b_coef;
} Program;

static void release(Program *p)
{
    if (p->b_starts.obj) PyBuffer_Release(&p->b_starts);
    if (p->b_code.obj) PyBuffer_Release(&p->b_code);
    if (p->b_coef.obj) PyBuffer_Release(&p->b_coef);
}

static int parse_program(PyObject *obj, Program *p, const char *what)
{
    memset(p, 0, sizeof(*p));
    if (!PyArg_ParseTuple(obj, "iiiiy*y*y*", &p->period, &p->step, &p->pad0, &p->n_s,
                          &p->b_starts, &p->b_code, &p->b_coef))
        return 0;
    p->starts = (const int *)p->b_starts.buf;
    p->code = (const int *)p->b_code.buf;
    p->coef = (const float *)p->b_coef.buf;
    p->n_ins = (int)(p->b_coef.len / (Py_ssize_t)sizeof(float));
    if (p->period < 1 || p->step < 0 || p->n_s < 1
        || p->b_starts.len != (Py_ssize_t)sizeof(int) * (p->period + 1)
        || p->b_code.len != (Py_ssize_t)sizeof(int) * 3 * p->n_ins
        || p->starts[0] != 0 || p->starts[p->period] != p->n_ins) {
        PyErr_Format(PyExc_ValueError, "stencil_surface: malformed %s program", what);
        return 0;
    }
    for (int r = 0; r < p->period; r++) {
        if (p->starts[r] >= p->starts[r + 1] || p->starts[r + 1] > p->n_ins
            || p->code[3 * p->starts[r]] > OP_MUL1) {
            PyErr_Format(PyExc_ValueError, "stencil_surface: malformed %s program", what);
            return 0;
        }
        for (int m = p->starts[r]; m < p->starts[r + 1]; m++) {
            const int op = p->code[3 * m];
            if (op < OP_ADD2 || op > OP_SCALE || (m > p->starts[r] && op <= OP_MUL1)) {
                PyErr_Format(PyExc_ValueError, "stencil_surface: malformed %s program", what);
                return 0;
            }
        }
    }
    return 1;
}

static inline int wrap(Py_ssize_t i, int n)
{
    Py_ssize_t m = i % n;
    return (int)(m < 0 ? m + n : m);
}

/* One instruction over n floats: o = sa + sb, sa - sb, sa * c, o + sa, o - sa, o + sa * c
 * or o * c (the ops of stencil.stencil_program; inlined into each caller's clone). */
static inline void apply_op(int op, float c, const float *sa, const float *sb, float *o,
                            Py_ssize_t n)
{
    switch (op) {
    case OP_ADD2: for (Py_ssize_t e = 0; e < n; e++) o[e] = sa[e] + sb[e]; break;
    case OP_SUB2: for (Py_ssize_t e = 0; e < n; e++) o[e] = sa[e] - sb[e]; break;
    case OP_MUL1: for (Py_ssize_t e = 0; e < n; e++) o[e] = sa[e] * c; break;
    case OP_ADD: for (Py_ssize_t e = 0; e < n; e++) o[e] = o[e] + sa[e]; break;
    case OP_SUB: for (Py_ssize_t e = 0; e < n; e++) o[e] = o[e] - sa[e]; break;
    case OP_MULADD:
        for (Py_ssize_t e = 0; e < n; e++) { const float t = sa[e] * c; o[e] = o[e] + t; }
        break;
    default: for (Py_ssize_t e = 0; e < n; e++) o[e] = o[e] * c; break;
    }
}

/* Run program p along a padded axis of vectors: sample j = q * period + r of out (vectors
 * of len floats, stride len) from the padded source vectors src[(q * step + a) * len ...].
 * For period 1 and step 1 every instruction is one contiguous loop over all samples. */
LW_CLONES
static void run_program(const Program *p, const float *src, int len, float *out)
{
    const int per = p->period, n_s = p->n_s;
    for (int r = 0; r < per; r++) {
        const int count = (n_s - r + per - 1) / per;
        const Py_ssize_t stride_o = (Py_ssize_t)per * len, stride_s = (Py_ssize_t)p->step * len;
        const Py_ssize_t n = (per == 1 && p->step == 1) ? (Py_ssize_t)count * len : len;
        const int reps = (per == 1 && p->step == 1) ? 1 : count;
        for (int ins = p->starts[r]; ins < p->starts[r + 1]; ins++) {
            const int op = p->code[3 * ins];
            const float c = p->coef[ins];
            for (int q = 0; q < reps; q++) {
                float *o = out + (Py_ssize_t)r * len + q * stride_o;
                const float *sa = src + (Py_ssize_t)p->code[3 * ins + 1] * len + q * stride_s;
                const float *sb = src + (Py_ssize_t)p->code[3 * ins + 2] * len + q * stride_s;
                apply_op(op, c, sa, sb, o, n);
            }
        }
    }
}

typedef struct {
    const double *x;
    float *pts, *nrm, *ext, *work;
    int *tag;                                   /* the padded row each ring slot holds */
    const Program *v0, *v1, *u0, *u1;
    int nu, nv, npu, npv, nf, f0, f1, win;
    float k;
} Block;

/* The rows of the padded u axis a program's phase r reads (relative to its repeat's first
 * row, q * step): taps lo..hi. */
static void phase_taps(const Program *p, int r, int *lo, int *hi)
{
    for (int m = p->starts[r]; m < p->starts[r + 1]; m++) {
        const int op = p->code[3 * m];
        if (op == OP_SCALE) continue;
        const int a = p->code[3 * m + 1];
        *lo = a < *lo ? a : *lo;
        *hi = a > *hi ? a : *hi;
        if (op == OP_ADD2 || op == OP_SUB2) {
            const int b = p->code[3 * m + 2];
            *lo = b < *lo ? b : *lo;
            *hi = b > *hi ? b : *hi;
        }
    }
}

/* Rows of smoothed net the u pass needs at once: one more than the farthest tap of the u
 * programs (the ring's size; see surface_block). */
static int u_window(const Program *u0, const Program *u1)
{
    int lo = 0, hi = 0;
    for (int r = 0; r < u0->period; r++) phase_taps(u0, r, &lo, &hi);
    for (int r = 0; r < u1->period; r++) phase_taps(u1, r, &lo, &hi);
    return hi + 1;
}

/* Phase r of program p (every tap a row of len floats: rows[tap]) into out, as run_program
 * does for one sample: the same operations on the same elements in the same order. */
LW_CLONES
static void run_rows(const Program *p, int r, float *const *rows, Py_ssize_t len, float *out)
{
    for (int ins = p->starts[r]; ins < p->starts[r + 1]; ins++) {
        const int op = p->code[3 * ins];
        const float c = p->coef[ins];
        const float *sa = op == OP_SCALE ? NULL : rows[p->code[3 * ins + 1]];
        const float *sb = (op == OP_ADD2 || op == OP_SUB2) ? rows[p->code[3 * ins + 2]] : NULL;
        apply_op(op, c, sa, sb, out, len);
    }
}

/* Padded u row pr (net row pr - pad0, wrapped) smoothed along v, the block's frames side by
 * side: points into a, v derivatives into d (if normals). */
LW_CLONES
static void smooth_row(const Block *g, int pr, float *XP, float *a, float *d)
{
    const int len = 3 * (g->f1 - g->f0), npv = g->npv, nv = g->nv, pv0 = g->v0->pad0;
    const Py_ssize_t cv_stride = (Py_ssize_t)g->nf * 3;
    const int row = wrap((Py_ssize_t)pr - g->u0->pad0, g->nu);
    const double *xrow = g->x + (Py_ssize_t)row * nv * cv_stride + (Py_ssize_t)g->f0 * 3;
    for (int col = 0; col < npv; col++) {
        const double *src = xrow + (Py_ssize_t)wrap(col - pv0, nv) * cv_stride;
        float *dst = XP + (Py_ssize_t)col * len;
        for (int e = 0; e < len; e++) dst[e] = (float)src[e];
    }
    run_program(g->v0, XP, len, a);
    if (d != NULL) run_program(g->v1, XP, len, d);
}

/* The arithmetic of stencil_surface (arguments checked, no Python objects touched). */
LW_CLONES
static void surface_block(const Block *g)
{
    float *pts = g->pts, *nrm = g->nrm, *ext = g->ext;
    const Program *v0 = g->v0, *u0 = g->u0, *u1 = g->u1;
    const int f0 = g->f0, win = g->win;
    const float k = g->k;
    const int normals = nrm != NULL, extents = ext != NULL;
    const int nvs = v0->n_s, nus = u0->n_s;
    const Py_ssize_t npts = (Py_ssize_t)nus * nvs;
    const int b = g->f1 - f0, len = 3 * b;
    const Py_ssize_t row_len = (Py_ssize_t)nvs * len;
    float *XP = g->work;                        /* one padded net row, float32 */
    float *A = XP + (Py_ssize_t)g->npv * len, *D = A + (Py_ssize_t)win * row_len;
    float *P = D + (Py_ssize_t)win * row_len, *SU = P + row_len, *SV = SU + row_len;
    float *N = SV + row_len, *LO = N + row_len, *HI = LO + row_len;
    float *rows_a[LW_MAX_WINDOW], *rows_d[LW_MAX_WINDOW];   /* win: checked */
    int *tag = g->tag;
    int any_nan = 0;

    for (int s = 0; s < win; s++) tag[s] = -1;
    /* u pass, one output row at a time, every frame at once: P[(j * b + fb) * 3 + c]; the
     * smoothed rows it reads are made as they are first needed, into slot (row % win) of the
     * ring (the rows one output row reads span fewer than win rows, so they never share a
     * slot, and later output rows read later rows: each is smoothed once, pads included) */
    for (int i = 0; i < nus; i++) {
        /* output row i is phase r, repeat q of the u programs (the same period and step) */
        const int r = i % u0->period, q = i / u0->period;
        const int base = q * u0->step;
        int lo = win, hi = -1;
        phase_taps(u0, r, &lo, &hi);
        if (normals) phase_taps(u1, r, &lo, &hi);
        for (int t = lo; t <= hi; t++) {
            const int pr = base + t, slot = pr % win;
            if (tag[slot] != pr) {
                smooth_row(g, pr, XP, A + (Py_ssize_t)slot * row_len,
                           normals ? D + (Py_ssize_t)slot * row_len : NULL);
                tag[slot] = pr;
            }
            rows_a[t] = A + (Py_ssize_t)slot * row_len;
            rows_d[t] = D + (Py_ssize_t)slot * row_len;
        }
        run_rows(u0, r, rows_a, row_len, P);
        if (extents) {
            if (i == 0)
                for (Py_ssize_t m = 0; m < row_len; m++) { LO[m] = P[m]; HI[m] = P[m]; }
            else
                for (Py_ssize_t m = 0; m < row_len; m++) {
                    const float v = P[m];
                    LO[m] = v < LO[m] ? v : LO[m];
                    HI[m] = v > HI[m] ? v : HI[m];
                }
            int nan = 0;
            for (Py_ssize_t m = 0; m < row_len; m++) nan |= P[m] != P[m];
            any_nan |= nan;
        }
        if (normals) {
            run_rows(u1, r, rows_a, row_len, SU);
            run_rows(u0, r, rows_d, row_len, SV);
            const Py_ssize_t m3 = row_len / 3;
            for (Py_ssize_t m = 0; m < m3; m++) {      /* normal_scale, operation by operation */
                const float *a = SU + 3 * m, *d = SV + 3 * m;
                float t, s, n0, n1, n2;
                n0 = a[1] * d[2]; t = a[2] * d[1]; n0 = n0 - t;
                s = n0 * n0;
                n1 = a[2] * d[0]; t = a[0] * d[2]; n1 = n1 - t;
                t = n1 * n1; s = s + t;
                n2 = a[0] * d[1]; t = a[1] * d[0]; n2 = n2 - t;
                t = n2 * n2; s = s + t;
                s = s < 1e-20f ? 1e-20f : s;          /* np.maximum: a NaN stays */
                s = sqrtf(s);
                s = 1.0f / s;
                N[3 * m] = n0 * s;
                N[3 * m + 1] = n1 * s;
                N[3 * m + 2] = n2 * s;
            }
        }
        /* row i of every frame: point j of frame fb is at P[(j * b + fb) * 3] */
        const Py_ssize_t step = (Py_ssize_t)b * 3;
        for (int fb = 0; fb < b; fb++) {
            const Py_ssize_t at = ((f0 + fb) * npts + (Py_ssize_t)i * nvs) * 3;
            float *po = pts + at;
            const float *ps = P + (Py_ssize_t)fb * 3;
            for (int j = 0; j < nvs; j++, po += 3, ps += step) {
                po[0] = ps[0] * k; po[1] = ps[1] * k; po[2] = ps[2] * k;
            }
            if (normals) {
                float *no = nrm + at;
                const float *ns = N + (Py_ssize_t)fb * 3;
                for (int j = 0; j < nvs; j++, no += 3, ns += step) {
                    no[0] = ns[0]; no[1] = ns[1]; no[2] = ns[2];
                }
            }
        }
    }
    if (extents)
        for (int fb = 0; fb < b; fb++)
            for (int c = 0; c < 3; c++) {
                float mn = LO[fb * 3 + c], mx = HI[fb * 3 + c];
                for (int j = 1; j < nvs; j++) {
                    const float lo = LO[((Py_ssize_t)j * b + fb) * 3 + c];
                    const float hi = HI[((Py_ssize_t)j * b + fb) * 3 + c];
                    mn = lo < mn ? lo : mn;
                    mx = hi > mx ? hi : mx;
                }
                if (any_nan) {   /* numpy's min and max propagate a NaN: so do these */
                    const float *po = pts + (f0 + fb) * npts * 3 + c;
                    for (Py_ssize_t m = 0; m < npts; m++)
                        if (po[3 * m] != po[3 * m]) { mn = mx = po[3 * m]; break; }
                }
                ext[(f0 + fb) * 6 + c] = mn * k;
                ext[(f0 + fb) * 6 + 3 + c] = mx * k;
            }
}

static PyObject *stencil_surface(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bx = {0}, bp = {0}, bn = {0}, be = {0}, bw = {0};
    PyObject *progs[4], *nrm_obj, *ext_obj;
    int nu, nv, nf, f0, f1, npu, npv;
    float k;
    Program prog[4];
    PyObject *result = NULL;
    static const char *names[4] = {"v", "v derivative", "u", "u derivative"};

    memset(prog, 0, sizeof(prog));              /* release() skips what was never taken */
    if (!PyArg_ParseTuple(args, "y*iiiiiiiOOOOfw*OOw*", &bx, &nu, &nv, &npu, &npv, &nf, &f0,
                          &f1, &progs[0], &progs[1], &progs[2], &progs[3], &k, &bp, &nrm_obj,
                          &ext_obj, &bw))
        return NULL;
    for (int i = 0; i < 4; i++)
        if (!parse_program(progs[i], &prog[i], names[i])) goto done;
    const int normals = nrm_obj != Py_None, extents = ext_obj != Py_None;
    if (normals && PyObject_GetBuffer(nrm_obj, &bn, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    if (extents && PyObject_GetBuffer(ext_obj, &be, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    const Program *v0 = &prog[0], *v1 = &prog[1], *u0 = &prog[2], *u1 = &prog[3];
    const int nvs = v0->n_s, nus = u0->n_s;
    const Py_ssize_t npts = (Py_ssize_t)nus * nvs;
    if (nu < 1 || nv < 1 || nf < 1 || f0 < 0 || f1 > nf || f0 >= f1 || npu < nu || npv < nv
        || v1->n_s != nvs || u1->n_s != nus || v0->pad0 != v1->pad0 || u0->pad0 != u1->pad0
        || u0->period != u1->period || u0->step != u1->step
        || u0->pad0 < 0 || v0->pad0 < 0 || nu + u0->pad0 > npu || nv + v0->pad0 > npv
        || bx.len != (Py_ssize_t)sizeof(double) * nu * nv * nf * 3
        || bp.len != (Py_ssize_t)sizeof(float) * nf * npts * 3
        || (normals && bn.len != bp.len)
        || (extents && be.len != (Py_ssize_t)sizeof(float) * nf * 6)) {
        PyErr_SetString(PyExc_ValueError, "stencil_surface: inconsistent shapes");
        goto done;
    }
    for (int i = 0; i < 4; i++) {      /* every tap inside the padded axis */
        const Program *p = &prog[i];
        const int n_pad = i < 2 ? npv : npu;
        for (int r = 0; r < p->period; r++) {
            const Py_ssize_t last = (Py_ssize_t)((p->n_s - 1 - r) / p->period) * p->step;
            for (int m = p->starts[r]; m < p->starts[r + 1]; m++) {
                const int op = p->code[3 * m], a = p->code[3 * m + 1], b = p->code[3 * m + 2];
                const int uses_b = op == OP_ADD2 || op == OP_SUB2;
                if (op != OP_SCALE && (a < 0 || last + a >= n_pad
                                       || (uses_b && (b < 0 || last + b >= n_pad)))) {
                    PyErr_Format(PyExc_ValueError, "stencil_surface: %s program reads past "
                                 "its padded axis", names[i]);
                    goto done;
                }
            }
        }
    }
    const int b = f1 - f0, len = 3 * b, win = u_window(u0, u1);
    if (win > LW_MAX_WINDOW) {
        PyErr_Format(PyExc_ValueError, "stencil_surface: the u programs reach %d rows (at most "
                     "%d)", win, LW_MAX_WINDOW);
        goto done;
    }
    const Py_ssize_t row_len = (Py_ssize_t)nvs * len;       /* a smoothed row: the block's frames */
    const Py_ssize_t need = (Py_ssize_t)npv * len + 2L * win * row_len + 6L * row_len;
    if (bw.len < (Py_ssize_t)sizeof(float) * need) {
        PyErr_SetString(PyExc_ValueError, "stencil_surface: workspace too small");
        goto done;
    }
    int tag[LW_MAX_WINDOW];
    Block blk = {(const double *)bx.buf, (float *)bp.buf, normals ? (float *)bn.buf : NULL,
                 extents ? (float *)be.buf : NULL, (float *)bw.buf, tag, v0, v1, u0, u1,
                 nu, nv, npu, npv, nf, f0, f1, win, k};
    Py_BEGIN_ALLOW_THREADS
    surface_block(&blk);
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < 4; i++) release(&prog[i]);    /* a failed parse's buffers too */
    if (bx.obj) PyBuffer_Release(&bx);
    if (bp.obj) PyBuffer_Release(&bp);
    if (bn.obj) PyBuffer_Release(&bn);
    if (be.obj) PyBuffer_Release(&be);
    if (bw.obj) PyBuffer_Release(&bw);
    return result;
}

/* out = m @ x for a CSR matrix (int32 indices, float64 data) and C-contiguous float64
 * x (n_col, n_vecs), out (n_row, n_vecs): each output row starts at zero and accumulates its
 * entries in index order, product then sum, as scipy's csr_matvecs does into a zero-filled
 * output (the same bits), without the separate pass that zero-fills it. */
LW_CLONES
static void csr_rows(Py_ssize_t n_row, Py_ssize_t n_vecs, const int *indptr, const int *indices,
                     const double *data, const double *x, double *out)
{
    for (Py_ssize_t i = 0; i < n_row; i++) {
        double *y = out + i * n_vecs;
        for (Py_ssize_t e = 0; e < n_vecs; e++) y[e] = 0.0;
        for (int jj = indptr[i]; jj < indptr[i + 1]; jj++) {
            const double a = data[jj];
            const double *xr = x + (Py_ssize_t)indices[jj] * n_vecs;
            for (Py_ssize_t e = 0; e < n_vecs; e++) { const double t = a * xr[e]; y[e] = y[e] + t; }
        }
    }
}

static PyObject *csr_matmul(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bi = {0}, bj = {0}, bd = {0}, bx = {0}, bo = {0};
    Py_ssize_t n_row, n_col, n_vecs;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "nnny*y*y*y*w*", &n_row, &n_col, &n_vecs, &bi, &bj, &bd, &bx,
                          &bo))
        return NULL;
    const int *indptr = (const int *)bi.buf, *indices = (const int *)bj.buf;
    const Py_ssize_t nnz = (Py_ssize_t)(bj.len / (Py_ssize_t)sizeof(int));
    int ok = n_row >= 0 && n_col >= 0 && n_vecs >= 0
             && bi.len == (Py_ssize_t)sizeof(int) * (n_row + 1)
             && bd.len == (Py_ssize_t)sizeof(double) * nnz
             && bx.len == (Py_ssize_t)sizeof(double) * n_col * n_vecs
             && bo.len == (Py_ssize_t)sizeof(double) * n_row * n_vecs
             && indptr[0] == 0 && indptr[n_row] == nnz;
    for (Py_ssize_t i = 0; ok && i < n_row; i++) ok = indptr[i] <= indptr[i + 1];
    for (Py_ssize_t jj = 0; ok && jj < nnz; jj++) ok = indices[jj] >= 0 && indices[jj] < n_col;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "csr_matmul: inconsistent shapes");
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    csr_rows(n_row, n_vecs, indptr, indices, (const double *)bd.buf, (const double *)bx.buf,
             (double *)bo.buf);
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&bi);
    PyBuffer_Release(&bj);
    PyBuffer_Release(&bd);
    PyBuffer_Release(&bx);
    PyBuffer_Release(&bo);
    return result;
}

/* Bone poses (lw_usd.muscles.pose._pose_points): component-major points p[3][nf][n], the
 * selected columns sel[ns] turned in place, frame by frame, with the same float64 operations
 * in the same order as the numpy path (_rotate, _turn), which gathers the columns, turns them
 * in whole-array passes and scatters them back. */
LW_CLONES
static void rotate_cols(double *p, Py_ssize_t nf, Py_ssize_t n, const Py_ssize_t *sel,
                        Py_ssize_t ns, const double *c, const double *s, const double *k)
{
    double *x = p, *y = p + nf * n, *z = p + 2 * nf * n;
    const double k0 = k[0], k1 = k[1], k2 = k[2];
    for (Py_ssize_t f = 0; f < nf; f++) {
        double *xf = x + f * n, *yf = y + f * n, *zf = z + f * n;
        const double *cf = c + f * ns, *sf = s + f * ns;
        for (Py_ssize_t j = 0; j < ns; j++) {
            const Py_ssize_t i = sel[j];
            const double X = xf[i], Y = yf[i], Z = zf[i], C = cf[j], S = sf[j];
            const double t = ((X * k0 + Y * k1) + Z * k2) * (1.0 - C);
            xf[i] = (X * C + (k1 * Z - k2 * Y) * S) + t * k0;
            yf[i] = (Y * C + (k2 * X - k0 * Z) * S) + t * k1;
            zf[i] = (Z * C + (k0 * Y - k1 * X) * S) + t * k2;
        }
    }
}

LW_CLONES
static void turn_cols(double *a, double *b, Py_ssize_t nf, Py_ssize_t n, const Py_ssize_t *sel,
                      Py_ssize_t ns, const double *c, const double *s)
{
    for (Py_ssize_t f = 0; f < nf; f++) {
        double *af = a + f * n, *bf = b + f * n;
        const double *cf = c + f * ns, *sf = s + f * ns;
        for (Py_ssize_t j = 0; j < ns; j++) {
            const Py_ssize_t i = sel[j];
            const double A = af[i], B = bf[i], C = cf[j], S = sf[j];
            af[i] = A * C - B * S;
            bf[i] = B * C + A * S;
        }
    }
}

static int cols_ok(Py_ssize_t nf, Py_ssize_t n, const Py_buffer *bp, const Py_buffer *bs,
                   const Py_buffer *bc, const Py_buffer *bsn)
{
    const Py_ssize_t ns = bs->len / (Py_ssize_t)sizeof(Py_ssize_t);
    if (nf < 0 || n < 0 || bp->len != (Py_ssize_t)sizeof(double) * 3 * nf * n
        || bs->len != (Py_ssize_t)sizeof(Py_ssize_t) * ns
        || bc->len != (Py_ssize_t)sizeof(double) * nf * ns || bsn->len != bc->len)
        return 0;
    const Py_ssize_t *sel = (const Py_ssize_t *)bs->buf;
    for (Py_ssize_t j = 0; j < ns; j++)
        if (sel[j] < 0 || sel[j] >= n) return 0;
    return 1;
}

static PyObject *pose_cols(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp = {0}, bs = {0}, bc = {0}, bsn = {0}, bk = {0};
    Py_ssize_t nf, n;
    int axis;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "w*nny*y*y*iy*", &bp, &nf, &n, &bs, &bc, &bsn, &axis, &bk))
        return NULL;
    if (!cols_ok(nf, n, &bp, &bs, &bc, &bsn) || axis < -1 || axis > 2
        || (axis == -1 && bk.len != (Py_ssize_t)sizeof(double) * 3)) {
        PyErr_SetString(PyExc_ValueError, "pose_cols: inconsistent shapes");
        goto done;
    }
    const Py_ssize_t ns = bs.len / (Py_ssize_t)sizeof(Py_ssize_t);
    double *p = (double *)bp.buf;
    Py_BEGIN_ALLOW_THREADS
    if (axis == -1) {
        rotate_cols(p, nf, n, (const Py_ssize_t *)bs.buf, ns, (const double *)bc.buf,
                    (const double *)bsn.buf, (const double *)bk.buf);
    } else {   /* a turn about coordinate axis `axis`: the pair (axis + 1, axis + 2) mod 3 */
        double *a = p + ((axis + 1) % 3) * nf * n, *b = p + ((axis + 2) % 3) * nf * n;
        turn_cols(a, b, nf, n, (const Py_ssize_t *)bs.buf, ns, (const double *)bc.buf,
                  (const double *)bsn.buf);
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&bp);
    PyBuffer_Release(&bs);
    PyBuffer_Release(&bc);
    PyBuffer_Release(&bsn);
    PyBuffer_Release(&bk);
    return result;
}

static PyObject *stencil_window(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *objs[2];
    Program prog[2];
    PyObject *result = NULL;
    memset(prog, 0, sizeof(prog));
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1]))
        return NULL;
    if (parse_program(objs[0], &prog[0], "u") && parse_program(objs[1], &prog[1], "u derivative"))
        result = PyLong_FromLong(u_window(&prog[0], &prog[1]));
    for (int i = 0; i < 2; i++) release(&prog[i]);   /* a failed parse's buffers too */
    return result;
}

static PyMethodDef methods[] = {
    {"stencil_surface", stencil_surface, METH_VARARGS,
     "stencil_surface(x, nu, nv, npu, npv, nf, f0, f1, v0, v1, u0, u1, k, points, normals, "
     "extent, work)\n"
     "Points, unit normals (or None) and extents (or None) of frames f0..f1-1."},
    {"stencil_window", stencil_window, METH_VARARGS,
     "stencil_window(u, u_derivative) -> rows of smoothed net stencil_surface keeps at once\n"
     "for these u programs (its workspace holds two rings of them)."},
    {"pose_cols", pose_cols, METH_VARARGS,
     "pose_cols(p, nf, n, sel, cos, sin, axis, k)\n"
     "Turn the columns sel (intp) of component-major float64 points p (3, nf, n) in place by\n"
     "the angles whose cos and sin are (nf, len(sel)): about the unit axis k (axis -1,\n"
     "Rodrigues), or about coordinate axis 0, 1 or 2 (k unused)."},
    {"csr_matmul", csr_matmul, METH_VARARGS,
     "csr_matmul(n_row, n_col, n_vecs, indptr, indices, data, x, out)\n"
     "out = m @ x for a CSR matrix (int32 indices, float64), C-contiguous float64 x, out."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels",
                                    "Compiled kernels of lw_usd.hbspline.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
