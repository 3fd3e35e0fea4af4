/* niswarm: the co-simulation master's hot loops in C.
 *
 * niswarm_batch_real / niswarm_batch_step: one FMI function (fmi2SetReal, fmi2GetReal,
 * fmi2DoStep) on many FMU instances in one call from Python.  Both stop at the first
 * instance whose status is above fmi2Warning and return its index (or -1 when all
 * succeeded); statuses[i] holds each status for the caller to check.
 *
 * niswarm_loop_run: whole communication points.  Per point k it makes exactly the FMI
 * calls, in exactly the order per instance, of the Python reference path (master/_execution.py with
 * the sequential or Jacobi algorithm): every slave's doStep from t_{k-1} (k > 0), read
 * every plant's outputs, check y finite, xi = L_f y + b_k (CSR, summed in scipy's order),
 * write xi, read u, check u finite, write u (Jacobi, k > 0: xi from the previous point's
 * positions, u read before xi is written).  The
 * arithmetic is the same sequence of IEEE operations as numpy's (compiled with
 * -ffp-contract=off: no fused multiply-add), so both paths give bit-identical results.
 * The function pointers are the instances' own (each FMU's library).
 *
 * Stages (master/_stage.py): kernels compiled from their own c/stage_*.c files, each a
 * function nsw_kernel(state, point, v) on one agent's 3-vector, attached to a signal:
 * MEASURED (after the position check, the true position through every kernel in order:
 * the measured position that xi sums), XI (one kernel computing agent i's xi instead of
 * L_f y + b), COMMAND (u after the finite check: the command recorded), PLANT_COMMAND (what
 * is written to the plant's u) and PLANT_INPUTS (kernels that write other plant inputs
 * themselves, after u).  A kernel's result is the same sequence of IEEE operations as its
 * stage's Python method, so both paths stay bit-identical.
 */
#include <limits.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "niswarm_stage.h"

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
    NSW_OK = 0, NSW_DO_STEP = 1, NSW_GET_Y = 2, NSW_Y_CHECK = 3, NSW_SET_XI = 4,
    NSW_GET_U = 5, NSW_U_NOT_FINITE = 6, NSW_SET_U = 7, NSW_MEASURE = 8, NSW_XI = 9,
    NSW_COMMAND = 10, NSW_INPUTS = 11
};

typedef struct {
    int phase, index, status;
    long k;
} niswarm_failure;

typedef struct niswarm_pool niswarm_pool;

/* One stage kernel and its state (NativeKernel in master/_stage.py). */
typedef struct {
    nsw_kernel fn;
    void *state;
} niswarm_stage;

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
    double y_bound2;                    /* flag a point whose |y_i|^2 is not <= this */
    double *last_out;                   /* (m, n_out): the plant outputs of the last point done */
    int jacobi;                         /* 0: sequential, 1: Jacobi */
    int fail_phase, fail_index, fail_status;  /* set when a point fails */
    long fail_k;
    niswarm_pool *pool;                 /* worker threads (niswarm_pool_start), or NULL */
    size_t n_stages;                    /* MEASURED kernels, in order (0: measured = true) */
    niswarm_stage *stages;
    double *last_meas;                  /* (m, 3): the measured positions of the last point */
    size_t n_command, n_plant_command, n_inputs;  /* kernels on the other signals */
    niswarm_stage *command, *plant_command, *inputs;
    niswarm_stage xi;                   /* fn NULL: xi = L_f y + b */
    double *applied;                    /* (m, 3): the command each plant applies now */
    const unsigned char *unguarded;     /* (m) nonzero: position not checked (or NULL) */
    size_t n_world;                     /* WORLD kernels, in order: on the plant outputs */
    niswarm_stage *world;
} niswarm_loop;

/* The slice of the work one thread does: agents [lo, hi) and, when it owns the steps,
 * step slots [step_lo, step_hi) (with s slaves per agent, agent i's are slots s*i ..
 * s*i + s - 1: its controller, its plant, then its estimator when it has one). */
typedef struct {
    size_t lo, hi, step_lo, step_hi;
} niswarm_slice;

/* The slaves per agent s when the step slots are s per agent (n_step == s * m, s >= 1),
 * else 0 (then only the two-pass loop of niswarm_loop_run can run). */
static size_t slots_per_agent(const niswarm_loop *c)
{
    if (c->m == 0 || c->n_step < c->m || c->n_step % c->m) return 0;
    return c->n_step / c->m;
}

static int fail(niswarm_failure *f, int phase, size_t i, int status, long k)
{
    f->phase = phase;
    f->index = (int)i;
    f->status = status;
    f->k = k;
    return 1;
}

static int read_block(const niswarm_slice *r, void *const *fns, void *const *comps,
                      const unsigned int *const *vrs, size_t width, double *values, int phase,
                      long k, niswarm_failure *f)
{
    for (size_t i = r->lo; i < r->hi; ++i) {
        int s = ((niswarm_real_fn)fns[i])(comps[i], vrs[i], width, values + i * width);
        if (s > 1) return fail(f, phase, i, s, k);
    }
    return 0;
}

static int write_block(const niswarm_slice *r, void *const *fns, void *const *comps,
                       const unsigned int *const *vrs, double *values, int phase, long k,
                       niswarm_failure *f)
{
    for (size_t i = r->lo; i < r->hi; ++i) {
        int s = ((niswarm_real_fn)fns[i])(comps[i], vrs[i], 3, values + 3 * i);
        if (s > 1) return fail(f, phase, i, s, k);
    }
    return 0;
}

static int finite_rows(const niswarm_slice *r, const double *v, size_t width, int phase,
                       long k, niswarm_failure *f)
{
    for (size_t i = r->lo; i < r->hi; ++i)
        for (size_t d = 0; d < 3; ++d)
            if (!isfinite(v[i * width + d])) return fail(f, phase, i, 0, k);
    return 0;
}

/* Flag point k when a position is not finite or may exceed the bound (y_bound2 is the
 * squared bound shrunk by a relative 1e-9, so no point the exact guard would stop passes):
 * the caller then redoes the point on the Python reference path, whose guard decides. */
static int check_positions(const niswarm_loop *c, const niswarm_slice *r, const double *y,
                           long k, niswarm_failure *f)
{
    for (size_t i = r->lo; i < r->hi; ++i) {
        if (c->unguarded && c->unguarded[i]) continue;
        const double *p = y + i * c->n_out;
        const double ss = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        if (!(ss <= c->y_bound2)) return fail(f, NSW_Y_CHECK, i, 0, k);
    }
    return 0;
}

/* Rows [lo, hi) of the plant outputs y at point k (j: its index in this call) through
 * every WORLD kernel, in place (v: the agent's row of n_out values, p.width = n_out). */
static int world(const niswarm_loop *c, const niswarm_slice *r, double *y, long k, long j,
                 niswarm_failure *f)
{
    nsw_point p = {k, j, 0, c->m, NULL, NULL, NULL, c->n_out, NULL};
    for (size_t i = r->lo; i < r->hi; ++i) {
        double *v = y + i * c->n_out;
        p.i = i;
        p.out = v;
        for (size_t s = 0; s < c->n_world; ++s) {
            const int st = c->world[s].fn(c->world[s].state, &p, v);
            if (st > 1) return fail(f, NSW_MEASURE, i, st, k);
        }
    }
    return 0;
}

/* The measured positions of rows [lo, hi) at point k (j: its index in this call) through
 * every MEASURED kernel: meas (m, 3). */
static int measure(const niswarm_loop *c, const niswarm_slice *r, const double *y, long k,
                   long j, double *meas, niswarm_failure *f)
{
    nsw_point p = {k, j, 0, c->m, NULL, NULL, NULL, 0, NULL};
    for (size_t i = r->lo; i < r->hi; ++i) {
        double v[3] = {y[i * c->n_out], y[i * c->n_out + 1], y[i * c->n_out + 2]};
        p.i = i;
        p.out = y + i * c->n_out;
        p.applied = c->applied + 3 * i;
        for (size_t s = 0; s < c->n_stages; ++s) {
            const int st = c->stages[s].fn(c->stages[s].state, &p, v);
            if (st > 1) return fail(f, NSW_MEASURE, i, st, k);
        }
        meas[3 * i] = v[0];
        meas[3 * i + 1] = v[1];
        meas[3 * i + 2] = v[2];
    }
    return 0;
}

/* xi = L_f y + b for rows [lo, hi): y rows of width `width` (positions first), xi, b (m, 3).
 * Each row sums in stored order from 0, then adds b: scipy's csr_matvecs, then np.add. */
static void graph_sum(const niswarm_loop *c, const niswarm_slice *r, const double *y,
                      size_t width, const double *b, double *xi)
{
    for (size_t i = r->lo; i < r->hi; ++i) {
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

static int phase_rank(int jacobi, int phase)
{   /* the order in which the one-thread loop meets the phases */
    /* phase:                 OK step y  y? xi u  u? u-set meas xi-k cmd inputs */
    static const int seq[] = {0, 1,   2, 3, 6, 7, 8, 10,   4,   5,   9,  11};
    static const int jac[] = {0, 1,   2, 3, 8, 5, 6, 10,   4,   7,   9,  11};
    return jacobi ? jac[phase] : seq[phase];
}

/* First half of point k (j-th of the call) on a slice: doStep from t_{k-1} (k > 0), read y,
 * measure it (meas, with stages), read u for Jacobi; only the parts whose phase ranks below
 * `limit` (INT_MAX: all; the parts come in rank order). */
static int point_first(const niswarm_loop *c, const niswarm_slice *r, long k, long j,
                       double *out, double *meas, double *u, niswarm_failure *f, int limit)
{
    const int jac = c->jacobi;
    if (k > 0 && limit > phase_rank(jac, NSW_DO_STEP)) {
        const double t = c->t0 + (double)(k - 1) * c->h;
        for (size_t i = r->step_lo; i < r->step_hi; ++i) {
            int s = ((niswarm_step_fn)c->step_fn[i])(c->step_comp[i], t, c->h, 1);
            if (s > 1) return fail(f, NSW_DO_STEP, i, s, k - 1);
        }
    }
    if (limit <= phase_rank(jac, NSW_GET_Y)) return 0;
    if (read_block(r, c->plant_get, c->plant_comp, c->plant_out_vr, c->n_out, out, NSW_GET_Y, k, f))
        return 1;
    if (limit <= phase_rank(jac, NSW_Y_CHECK)) return 0;
    if (c->n_world && world(c, r, out, k, j, f)) return 1;
    if (check_positions(c, r, out, k, f)) return 1;
    if (c->n_stages && limit > phase_rank(jac, NSW_MEASURE) && measure(c, r, out, k, j, meas, f))
        return 1;
    if (jac && k > 0 && limit > phase_rank(jac, NSW_GET_U)) {
        if (read_block(r, c->ctrl_get, c->ctrl_comp, c->ctrl_out_vr, 3, u, NSW_GET_U, k, f)) return 1;
        if (limit > phase_rank(jac, NSW_U_NOT_FINITE) &&
            finite_rows(r, u, 3, NSW_U_NOT_FINITE, k, f)) return 1;
    }
    return 0;
}

/* Second half (needs every agent's y): xi, write xi, (read u), write u.  `y` holds the
 * point's plant outputs (rows of n_out: the true positions the COMMAND kernels see),
 * `pos` its measured positions in rows of `width`, `prev` the previous point's (Jacobi,
 * k > 0: xi from those, the base station's inputs; u read in the first half); at k = 0
 * every algorithm runs the sequential order; j: the point's index in this call. */
static int point_second(const niswarm_loop *c, const niswarm_slice *r, long k, long j,
                        const double *y, const double *b, const double *pos, const double *prev,
                        size_t width, double *xi, double *u, niswarm_failure *f)
{
    const int jacobi = c->jacobi && k > 0;
    const double *used = jacobi ? prev : pos;
    if (c->xi.fn) {
        nsw_point p = {k, j, 0, c->m, NULL, NULL, used, width, NULL};
        for (size_t i = r->lo; i < r->hi; ++i) {
            p.i = i;
            p.b = b + 3 * i;
            const int st = c->xi.fn(c->xi.state, &p, xi + 3 * i);
            if (st > 1) return fail(f, NSW_XI, i, st, k);
        }
    } else {
        graph_sum(c, r, used, width, b, xi);
    }
    if (write_block(r, c->ctrl_set, c->ctrl_comp, c->ctrl_in_vr, xi, NSW_SET_XI, k, f)) return 1;
    if (!jacobi) {
        if (read_block(r, c->ctrl_get, c->ctrl_comp, c->ctrl_out_vr, 3, u, NSW_GET_U, k, f)) return 1;
        if (finite_rows(r, u, 3, NSW_U_NOT_FINITE, k, f)) return 1;
    }
    nsw_point p = {k, j, 0, c->m, NULL, NULL, NULL, 0, NULL};
    for (size_t i = r->lo; i < r->hi; ++i) {
        double *v = u + 3 * i, *a = c->applied + 3 * i;
        p.i = i;
        p.out = y + i * c->n_out;
        for (size_t s = 0; s < c->n_command; ++s) {
            const int st = c->command[s].fn(c->command[s].state, &p, v);
            if (st > 1) return fail(f, NSW_COMMAND, i, st, k);
        }
        a[0] = v[0]; a[1] = v[1]; a[2] = v[2];
        for (size_t s = 0; s < c->n_plant_command; ++s) {
            const int st = c->plant_command[s].fn(c->plant_command[s].state, &p, a);
            if (st > 1) return fail(f, NSW_COMMAND, i, st, k);
        }
    }
    if (write_block(r, c->plant_set, c->plant_comp, c->plant_in_vr, c->applied, NSW_SET_U, k, f))
        return 1;
    for (size_t i = r->lo; i < r->hi; ++i) {
        double dummy[3] = {0.0, 0.0, 0.0};
        p.i = i;
        p.out = y + i * c->n_out;
        for (size_t s = 0; s < c->n_inputs; ++s) {
            const int st = c->inputs[s].fn(c->inputs[s].state, &p, dummy);
            if (st > 1) return fail(f, NSW_INPUTS, i, st, k);
        }
    }
    return 0;
}

/* Keep the plant outputs and measured positions of the last point done (the next call's
 * Jacobi xi needs them). */
static void keep_last(niswarm_loop *c, const double *out, const double *meas, long done)
{
    if (done <= 0) return;
    const double *src = out + (size_t)(done - 1) * c->m * c->n_out;
    for (size_t i = 0; i < c->m * c->n_out; ++i) c->last_out[i] = src[i];
    if (!c->n_stages) return;
    src = meas + (size_t)(done - 1) * c->m * 3;
    for (size_t i = 0; i < c->m * 3; ++i) c->last_meas[i] = src[i];
}

/* Where point j's measured positions are (rows of *width): meas with stages, else y. */
static double *measured(const niswarm_loop *c, double *out, double *meas, long j,
                        size_t *width)
{
    *width = c->n_stages ? 3 : c->n_out;
    return c->n_stages ? meas + (size_t)j * c->m * 3 : out + (size_t)j * c->m * c->n_out;
}

/* The measured positions of the point before point j of this call (the last call's last). */
static const double *previous(const niswarm_loop *c, double *out, double *meas, long j)
{
    size_t width;
    if (j > 0) return measured(c, out, meas, j - 1, &width);
    return c->n_stages ? c->last_meas : c->last_out;
}

static void report(niswarm_loop *c, const niswarm_failure *f)
{
    c->fail_phase = f->phase;
    c->fail_index = f->index;
    c->fail_status = f->status;
    c->fail_k = f->k;
}

/* ------------------------------------------------------------------ worker threads
 * n threads (the caller is thread 0) each own a contiguous slice of agents and the s
 * step slots of each.  Every thread runs point k0's first half on its slice; barrier; then
 * per point k, on its slice, point k's second half followed by point k + 1's first half
 * (none after the call's last point); barrier.  One barrier per point: point k + 1's first
 * half of a slice needs only that slice's point-k second half (its own instances, done by
 * the same thread just before), and point k + 1's second half needs every slice's first
 * half of k + 1 (the barrier).  Point j's rows of out, meas, xi and u are written only by
 * point j's halves, and every kernel works on its own agent's state and point j's rows, so
 * a slice running ahead into k + 1 changes nothing another slice's second half of k reads.
 * Each FMU instance gets exactly the calls, in exactly the order, of the one-thread loop;
 * only calls on different instances overlap (the FMUs keep no shared mutable state), so
 * the results are bit-identical.  After a barrier every thread sees every failure and all
 * stop at the same point; the failure reported is the one the one-thread loop meets first:
 * one of point k's second half (lowest phase rank, then lowest index; a slice whose second
 * half failed does not start k + 1), else one of point k + 1's first half. */
#include <pthread.h>
#include <stdlib.h>

struct niswarm_pool {
    niswarm_loop *c;
    int n;
    pthread_t *threads;
    pthread_barrier_t barrier;
    niswarm_slice *slices;
    niswarm_failure *fails;            /* (2 parities, 2 halves, n threads) */
    long k0, count, done;
    const double *b;
    double *out, *xi, *u, *meas;
    int quit, ready, parity;
    pthread_mutex_t gate;              /* workers wait here until every thread exists */
    pthread_cond_t opened;
};

typedef struct {
    niswarm_pool *pool;
    int id;
} niswarm_worker;

enum { NSW_FIRST_HALF = 0, NSW_SECOND_HALF = 1 };

/* Thread id's failure slot of `half` in set `parity`. */
static niswarm_failure *fail_slot(const niswarm_pool *p, int parity, int half, int id)
{
    return &p->fails[((size_t)parity * 2 + (size_t)half) * (size_t)p->n + (size_t)id];
}

/* Failure slots come in two sets used on alternate barriers: a thread writes its slots of
 * set `parity` before a barrier and every thread reads that whole set after it; the next
 * point writes the other set, which nobody reads until the next barrier (by then every
 * thread has finished reading this one). */
static int any_failure(const niswarm_pool *p, int parity, int half)
{
    for (int i = 0; i < p->n; ++i)
        if (fail_slot(p, parity, half, i)->phase != NSW_OK) return 1;
    return 0;
}

static void pool_points(niswarm_pool *p, int id)
{
    const niswarm_loop *c = p->c;
    const niswarm_slice *r = &p->slices[id];
    const size_t m = c->m;
    int parity = 0;
    size_t width;
    niswarm_failure *f = fail_slot(p, parity, NSW_FIRST_HALF, id);
    fail_slot(p, parity, NSW_SECOND_HALF, id)->phase = NSW_OK;
    f->phase = NSW_OK;
    point_first(c, r, p->k0, 0, p->out, measured(c, p->out, p->meas, 0, &width), p->u, f,
                INT_MAX);
    pthread_barrier_wait(&p->barrier);
    if (any_failure(p, parity, NSW_FIRST_HALF)) {
        if (id == 0) p->parity = parity;
        return;
    }
    for (long j = 0; j < p->count; ++j) {
        const long k = p->k0 + j;
        double *pos = measured(c, p->out, p->meas, j, &width);
        parity ^= 1;
        niswarm_failure *second = fail_slot(p, parity, NSW_SECOND_HALF, id);
        niswarm_failure *first = fail_slot(p, parity, NSW_FIRST_HALF, id);
        second->phase = NSW_OK;
        first->phase = NSW_OK;
        if (!point_second(c, r, k, j, p->out + (size_t)j * m * c->n_out,
                          p->b + (size_t)j * m * 3, pos, previous(c, p->out, p->meas, j),
                          width, p->xi + (size_t)j * m * 3, p->u + (size_t)j * m * 3, second)
            && j + 1 < p->count) {
            size_t width1;
            point_first(c, r, k + 1, j + 1, p->out + (size_t)(j + 1) * m * c->n_out,
                        measured(c, p->out, p->meas, j + 1, &width1),
                        p->u + (size_t)(j + 1) * m * 3, first, INT_MAX);
        }
        pthread_barrier_wait(&p->barrier);
        if (any_failure(p, parity, NSW_SECOND_HALF)) break;
        if (id == 0) p->done = j + 1;
        if (any_failure(p, parity, NSW_FIRST_HALF)) break;
    }
    if (id == 0) p->parity = parity;
}

static void *pool_main(void *arg)
{
    niswarm_worker *w = arg;
    niswarm_pool *p = w->pool;
    pthread_mutex_lock(&p->gate);
    while (!p->ready && !p->quit) pthread_cond_wait(&p->opened, &p->gate);
    /* Not p->quit: a stop right after the start may set it before this thread got here,
     * and the stopper then waits at the barrier for this thread (a hang, seen when a run
     * was freed straight after instantiation).  Only a start that failed keeps us out. */
    const int quit = !p->ready;
    pthread_mutex_unlock(&p->gate);
    while (!quit) {
        pthread_barrier_wait(&p->barrier);  /* a job (or quit) is posted */
        if (p->quit) break;
        pool_points(p, w->id);
        pthread_barrier_wait(&p->barrier);  /* job finished */
    }
    free(w);
    return NULL;
}

static void pool_free(niswarm_pool *p)
{
    pthread_barrier_destroy(&p->barrier);
    pthread_mutex_destroy(&p->gate);
    pthread_cond_destroy(&p->opened);
    free(p->threads); free(p->slices); free(p->fails); free(p);
}

/* Start n - 1 worker threads for loop c (n >= 2; agents split as evenly as possible).
 * Returns 0, or -1 when threads cannot be created (c->pool stays NULL). */
int niswarm_pool_start(niswarm_loop *c, int n)
{
    const size_t per = slots_per_agent(c);
    if (n < 2 || !per || (size_t)n > c->m) return -1;
    niswarm_pool *p = calloc(1, sizeof *p);
    if (!p) return -1;
    p->c = c;
    p->n = n;
    p->threads = calloc((size_t)n, sizeof *p->threads);
    p->slices = calloc((size_t)n, sizeof *p->slices);
    p->fails = calloc(4 * (size_t)n, sizeof *p->fails);
    if (!p->threads || !p->slices || !p->fails || pthread_barrier_init(&p->barrier, NULL, (unsigned)n)) {
        free(p->threads); free(p->slices); free(p->fails); free(p);
        return -1;
    }

    for (int i = 0; i < n; ++i) {
        p->slices[i].lo = c->m * (size_t)i / (size_t)n;
        p->slices[i].hi = c->m * (size_t)(i + 1) / (size_t)n;
        p->slices[i].step_lo = per * p->slices[i].lo;
        p->slices[i].step_hi = per * p->slices[i].hi;
    }
    pthread_mutex_init(&p->gate, NULL);
    pthread_cond_init(&p->opened, NULL);
    int started = 1;
    for (int i = 1; i < n; ++i) {
        niswarm_worker *w = malloc(sizeof *w);
        if (!w) break;
        w->pool = p;
        w->id = i;
        if (pthread_create(&p->threads[i], NULL, pool_main, w)) {
            free(w);
            break;
        }
        ++started;
    }
    pthread_mutex_lock(&p->gate);
    p->ready = started == n;
    p->quit = !p->ready;
    pthread_cond_broadcast(&p->opened);
    pthread_mutex_unlock(&p->gate);
    if (p->quit) {  /* fewer threads than asked: the started ones exit at the gate */
        for (int i = 1; i < started; ++i) pthread_join(p->threads[i], NULL);
        pool_free(p);
        return -1;
    }
    c->pool = p;
    return 0;
}

/* Stop and join the worker threads of c (no-op without a pool). */
void niswarm_pool_stop(niswarm_loop *c)
{
    niswarm_pool *p = c->pool;
    if (!p) return;
    p->quit = 1;
    pthread_barrier_wait(&p->barrier);  /* the workers wake, see quit and exit */
    for (int i = 1; i < p->n; ++i) pthread_join(p->threads[i], NULL);
    pool_free(p);
    c->pool = NULL;
}

static long pool_run(niswarm_loop *c, long k0, long count, const double *b, double *out,
                     double *xi, double *u, double *meas)
{
    niswarm_pool *p = c->pool;
    p->k0 = k0; p->count = count; p->b = b; p->out = out; p->xi = xi; p->u = u; p->done = 0;
    p->meas = meas;
    pthread_barrier_wait(&p->barrier);  /* post the job */
    pool_points(p, 0);
    pthread_barrier_wait(&p->barrier);  /* every worker finished */
    const niswarm_failure *first = NULL;
    /* the set of the last barrier: a second-half failure first (the one-thread loop stops
     * there), else a first-half one (of the point after the last one done) */
    const int half = any_failure(p, p->parity, NSW_SECOND_HALF) ? NSW_SECOND_HALF : NSW_FIRST_HALF;
    for (int i = 0; i < p->n && p->done < count; ++i) {
        const niswarm_failure *f = fail_slot(p, p->parity, half, i);
        if (f->phase == NSW_OK) continue;
        if (!first || phase_rank(c->jacobi, f->phase) < phase_rank(c->jacobi, first->phase)
            || (f->phase == first->phase && f->index < first->index))
            first = f;
    }
    if (first) report(c, first);
    keep_last(c, out, meas, p->done);
    return p->done;
}

/* One thread, agent i's s slaves in step slots s*i .. s*i + s - 1: point k0's first
 * half, then per point k the second half of k and the first half of k + 1 agent by agent,
 * so each instance is touched once per point (not twice, as in two passes over every
 * agent): the same calls per instance in the same order, so the same bits.  Failures: a
 * failure of point k's second half stops at once (everything before it in the one-thread
 * order is done); after a failure of point k + 1's first half at agent a (phase rank r) the
 * later agents still take point k's second half and the parts of k + 1 ranking below r,
 * which the one-thread order makes before it, and the failure reported is the first in that
 * order (lowest rank, then lowest agent). */
static long run_fused(niswarm_loop *c, long k0, long count, const double *b, double *out,
                      double *xi, double *u, double *meas)
{
    const size_t m = c->m, per = slots_per_agent(c);
    const niswarm_slice all = {0, m, 0, c->n_step};
    niswarm_failure f = {NSW_OK, 0, 0, 0};
    size_t width, width1;
    if (point_first(c, &all, k0, 0, out, measured(c, out, meas, 0, &width), u, &f, INT_MAX)) {
        report(c, &f);
        keep_last(c, out, meas, 0);
        return 0;
    }
    for (long j = 0; j < count; ++j) {
        const long k = k0 + j;
        double *pos = measured(c, out, meas, j, &width);
        const double *prev = previous(c, out, meas, j), *bj = b + (size_t)j * m * 3;
        const double *yj = out + (size_t)j * m * c->n_out;
        double *x = xi + (size_t)j * m * 3, *v = u + (size_t)j * m * 3;
        if (j + 1 == count) {
            if (point_second(c, &all, k, j, yj, bj, pos, prev, width, x, v, &f)) {
                report(c, &f);
                keep_last(c, out, meas, j);
                return j;
            }
            break;
        }
        double *o1 = out + (size_t)(j + 1) * m * c->n_out, *v1 = u + (size_t)(j + 1) * m * 3;
        double *pos1 = measured(c, out, meas, j + 1, &width1);
        niswarm_failure next = {NSW_OK, 0, 0, 0};
        int limit = INT_MAX;
        for (size_t i = 0; i < m; ++i) {
            const niswarm_slice one = {i, i + 1, per * i, per * i + per};
            if (point_second(c, &one, k, j, yj, bj, pos, prev, width, x, v, &f)) {
                report(c, &f);
                keep_last(c, out, meas, j);
                return j;
            }
            niswarm_failure g = {NSW_OK, 0, 0, 0};
            if (point_first(c, &one, k + 1, j + 1, o1, pos1, v1, &g, limit)) {
                next = g;  /* ranks below every failure met so far: the first in order */
                limit = phase_rank(c->jacobi, g.phase);
            }
        }
        if (next.phase != NSW_OK) {
            report(c, &next);
            keep_last(c, out, meas, j + 1);
            return j + 1;
        }
    }
    keep_last(c, out, meas, count);
    return count;
}

/* Points k0 .. k0 + count - 1.  b: (count, m, 3); out: (count, m, n_out) plant outputs;
 * xi, u: (count, m, 3); meas: (count, m, 3) measured positions (used with stages only; the
 * noise stages' rows must cover the same points).  Returns the number of points completed
 * (count on success); on a failure c->fail_* say where (fail_k: the point; for a doStep,
 * the step's start point). */
long niswarm_loop_run(niswarm_loop *c, long k0, long count, const double *b, double *out,
                      double *xi, double *u, double *meas)
{
    const size_t m = c->m;
    c->fail_phase = NSW_OK;
    if (c->pool) return pool_run(c, k0, count, b, out, xi, u, meas);
    if (slots_per_agent(c)) return run_fused(c, k0, count, b, out, xi, u, meas);
    const niswarm_slice all = {0, m, 0, c->n_step};
    niswarm_failure f = {NSW_OK, 0, 0, 0};
    for (long j = 0; j < count; ++j) {
        const long k = k0 + j;
        double *o = out + (size_t)j * m * c->n_out;
        double *x = xi + (size_t)j * m * 3, *v = u + (size_t)j * m * 3;
        size_t width;
        double *pos = measured(c, out, meas, j, &width);
        if (point_first(c, &all, k, j, o, pos, v, &f, INT_MAX)
            || point_second(c, &all, k, j, o, b + (size_t)j * m * 3, pos,
                            previous(c, out, meas, j), width, x, v, &f)) {
            report(c, &f);
            keep_last(c, out, meas, j);
            return j;
        }
    }
    keep_last(c, out, meas, count);
    return count;
}
