/* niswarm: the co-simulation master's hot loops in C.
 *
 * niswarm_batch_real / niswarm_batch_step: one FMI function (fmi2SetReal, fmi2GetReal,
 * fmi2DoStep) on many FMU instances in one call from Python.  Both stop at the first
 * instance whose status is above fmi2Warning and return its index (or -1 when all
 * succeeded); statuses[i] holds each status for the caller to check.
 *
 * niswarm_loop_run: whole communication points.  Per point k it makes exactly the FMI
 * calls, in exactly the order, of the Python reference path (master/_execution.py with
 * the sequential or Jacobi algorithm): every slave's doStep from t_{k-1} (k > 0), read
 * every plant's outputs, check y finite, xi = L_f y + b_k (CSR, summed in scipy's order),
 * write xi, read u, check u finite, write u (Jacobi: read u before computing xi).  The
 * arithmetic is the same sequence of IEEE operations as numpy's (compiled with
 * -ffp-contract=off: no fused multiply-add), so both paths give bit-identical results.
 * The function pointers are the instances' own (each FMU's library).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef int (*niswarm_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*niswarm_step_fn)(void *, double, double, int);

int niswarm_batch_real(size_t n, void *const *fns, void *const *comps,
                       const unsigned int *const *vrs, size_t k, double *values, int *statuses)
{
    for (size_t i = 0; i < n; ++i) {
        statuses[i] = ((niswarm_real_fn)fns[i])(comps[i], vrs[i], k, values + i * k);
        if (statuses[i] > 1) return (int)i;
    }
    return -1;
}

int niswarm_batch_step(size_t n, void *const *fns, void *const *comps, double t, double h,
                       int *statuses)
{
    for (size_t i = 0; i < n; ++i) {
        statuses[i] = ((niswarm_step_fn)fns[i])(comps[i], t, h, 1);
        if (statuses[i] > 1) return (int)i;
    }
    return -1;
}

/* Phases, as reported in niswarm_loop.fail_phase (values match LoopPhase in _batch.py). */
enum {
    NSW_OK = 0, NSW_DO_STEP = 1, NSW_GET_Y = 2, NSW_Y_NOT_FINITE = 3, NSW_SET_XI = 4,
    NSW_GET_U = 5, NSW_U_NOT_FINITE = 6, NSW_SET_U = 7
};

typedef struct {
    size_t m;                           /* agents */
    size_t n_out;                       /* plant outputs read per agent: 3 positions + extras */
    void *const *plant_get, *const *plant_set, *const *plant_comp;
    const unsigned int *const *plant_out_vr, *const *plant_in_vr;
    void *const *ctrl_get, *const *ctrl_set, *const *ctrl_comp;
    const unsigned int *const *ctrl_in_vr, *const *ctrl_out_vr;
    size_t n_step;                      /* every slave in step order */
    void *const *step_fn, *const *step_comp;
    const int32_t *indptr, *indices;    /* L_f in CSR */
    const double *data;
    double t0, h;                       /* t_k = t0 + k h */
    int jacobi;                         /* 0: sequential, 1: Jacobi */
    int fail_phase, fail_index, fail_status;  /* set when a point fails */
    long fail_k;
} niswarm_loop;

static int fail(niswarm_loop *c, int phase, size_t i, int status, long k)
{
    c->fail_phase = phase;
    c->fail_index = (int)i;
    c->fail_status = status;
    c->fail_k = k;
    return 1;
}

static int read_block(niswarm_loop *c, void *const *fns, void *const *comps,
                      const unsigned int *const *vrs, size_t width, double *values, int phase,
                      long k)
{
    for (size_t i = 0; i < c->m; ++i) {
        int s = ((niswarm_real_fn)fns[i])(comps[i], vrs[i], width, values + i * width);
        if (s > 1) return fail(c, phase, i, s, k);
    }
    return 0;
}

static int finite_rows(niswarm_loop *c, const double *v, size_t width, int phase, long k)
{
    for (size_t i = 0; i < c->m; ++i)
        for (size_t d = 0; d < 3; ++d)
            if (!isfinite(v[i * width + d])) return fail(c, phase, i, 0, k);
    return 0;
}

/* xi = L_f y + b: y rows of width `width` (positions first), xi and b (m, 3). */
static void graph_sum(const niswarm_loop *c, const double *y, size_t width, const double *b,
                      double *xi)
{
    for (size_t i = 0; i < c->m; ++i) {
        double acc[3] = {0.0, 0.0, 0.0};
        for (int32_t jj = c->indptr[i]; jj < c->indptr[i + 1]; ++jj) {
            const double a = c->data[jj];
            const double *x = y + (size_t)c->indices[jj] * width;
            acc[0] += a * x[0];
            acc[1] += a * x[1];
            acc[2] += a * x[2];
        }
        xi[3 * i] = acc[0] + b[3 * i];
        xi[3 * i + 1] = acc[1] + b[3 * i + 1];
        xi[3 * i + 2] = acc[2] + b[3 * i + 2];
    }
}

static int exchange(niswarm_loop *c, long k, const double *b, double *out, double *xi, double *u)
{
    if (read_block(c, c->plant_get, c->plant_comp, c->plant_out_vr, c->n_out, out, NSW_GET_Y, k))
        return 1;
    if (finite_rows(c, out, c->n_out, NSW_Y_NOT_FINITE, k)) return 1;
    if (c->jacobi) {
        if (read_block(c, c->ctrl_get, c->ctrl_comp, c->ctrl_out_vr, 3, u, NSW_GET_U, k)) return 1;
        if (finite_rows(c, u, 3, NSW_U_NOT_FINITE, k)) return 1;
    }
    graph_sum(c, out, c->n_out, b, xi);
    for (size_t i = 0; i < c->m; ++i) {
        int s = ((niswarm_real_fn)c->ctrl_set[i])(c->ctrl_comp[i], c->ctrl_in_vr[i], 3, xi + 3 * i);
        if (s > 1) return fail(c, NSW_SET_XI, i, s, k);
    }
    if (!c->jacobi) {
        if (read_block(c, c->ctrl_get, c->ctrl_comp, c->ctrl_out_vr, 3, u, NSW_GET_U, k)) return 1;
        if (finite_rows(c, u, 3, NSW_U_NOT_FINITE, k)) return 1;
    }
    for (size_t i = 0; i < c->m; ++i) {
        int s = ((niswarm_real_fn)c->plant_set[i])(c->plant_comp[i], c->plant_in_vr[i], 3, u + 3 * i);
        if (s > 1) return fail(c, NSW_SET_U, i, s, k);
    }
    return 0;
}

/* Points k0 .. k0 + count - 1.  b: (count, m, 3); out: (count, m, n_out) plant outputs;
 * xi, u: (count, m, 3).  Returns the number of points completed (count on success); on a
 * failure c->fail_* say where (fail_k: the point; for a doStep, the step's start point). */
long niswarm_loop_run(niswarm_loop *c, long k0, long count, const double *b, double *out,
                      double *xi, double *u)
{
    const size_t m = c->m;
    c->fail_phase = NSW_OK;
    for (long j = 0; j < count; ++j) {
        const long k = k0 + j;
        if (k > 0) {
            const double t = c->t0 + (double)(k - 1) * c->h;
            for (size_t i = 0; i < c->n_step; ++i) {
                int s = ((niswarm_step_fn)c->step_fn[i])(c->step_comp[i], t, c->h, 1);
                if (s > 1) { fail(c, NSW_DO_STEP, i, s, k - 1); return j; }
            }
        }
        if (exchange(c, k, b + (size_t)j * m * 3, out + (size_t)j * m * c->n_out,
                     xi + (size_t)j * m * 3, u + (size_t)j * m * 3))
            return j;
    }
    return count;
}
