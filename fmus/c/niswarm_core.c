/* niswarm_core.c: the model-independent core of every niswarm FMU (hand-written).
 *
 * The entry points of FMI 2.0 (niswarm_fmi2.c) and FMI 3.0 (niswarm_fmi3.c) are thin
 * translations onto the functions declared in niswarm_core.h; everything below is shared,
 * so the FMI 2.0 and the FMI 3.0 FMU of a model run the same code.
 *
 * One core for every model: the model itself is the constant table `nsw_model`
 * (niswarm_model.h) generated next to the CasADi C code.  Four kinds of model:
 *
 *  - NSW_KIND_ODE: doStep integrates x' = ode(x, u, p) with fixed RK4 sub-steps of
 *    the parameter `integration_step`; an integer number of sub-steps per communication
 *    step, the last one shortened so that it lands exactly on the communication point.
 *  - NSW_KIND_LINEAR: x' = A x + B u is discretised exactly for the communication step
 *    h that doStep receives (matrix exponential of [[A, B], [0, 0]] h by scaling and
 *    squaring with a Taylor series), cached per instance for the last h.
 *  - NSW_KIND_STATIC: no state; y = output(t, u, p) with t the instance's current time
 *    (startTime during initialisation, t + h after doStep(t, h)); doStep only
 *    advances the time.
 *  - NSW_KIND_DISCRETE: a sampled system (e.g. a Kalman filter): doStep(t, h) replaces
 *    the state by update(x, u, p, h) once, whatever h is.  With a `correct` entry, the
 *    part of output and update free of h (the measurement correction) is c = correct(x,
 *    u, p), evaluated with the outputs and kept with them (valid while they are), else by
 *    doStep: y = output(x, u, p, c), x <- update(x, u, p, h, c).
 *
 * ODE models may declare seeded noise states (niswarm_model.h): white-noise samples drawn
 * after every step from a counter-based generator whose counter is itself a state.
 * ODE models may also declare a discrete update (the `update` entry, e.g. a flight
 * controller's tick): x <- update(x, u, p, dt) after every RK4 sub-step (after the
 * projection), so the sub-step is the update's period.  Such a model fixes its
 * `integration_step` at the start value and accepts only communication steps that are
 * whole multiples of it.
 *
 * Inputs are held constant over a communication step (zero-order hold).  Outputs are
 * evaluated on demand from the current state and the current inputs, so setting an input
 * followed by reading an output reflects direct feedthrough at once.
 *
 * doStep refuses a currentCommunicationPoint that is not the instance's own time (to
 * NSW_TIME_RTOL, below): a master that skips or repeats a step gets an error status and a message.
 *
 * No mutable globals: every piece of runtime state lives in the Instance, so many
 * instances can share one loaded library.  Every invalid call returns an error status with a
 * message through the logger callback and never aborts the process.
 *
 * Memory: an instance is one allocation (the Instance record, hot fields first, then x, u,
 * p, y and the linear matrices in the order a step reads them, cache-line aligned), so a swarm of thousands of instances keeps a small
 * working set.  Scratch that lives only during one call (RK4 stages, the ODE invariants,
 * CasADi's arg/res/iw/w) is a Work on the calling thread's stack (NSW_STACK_CELLS cells;
 * larger models get a scratch block of their own in the instance): it is shared by every
 * instance a thread steps and never outlives the call, so instances stay independent and
 * thread-agnostic (an instance may be called from any thread, one call at a time).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>

#include <stdlib.h>
#include <string.h>

#include "niswarm_core.h"

#define NSW_SNAPSHOT_MAGIC 0x4e535731u /* "NSW1" */
#define NSW_SERIAL_VERSION 1
#define NSW_MAX_SUBSTEPS 100000000LL
#define NSW_TAYLOR_TERMS 30
/* The step accepts a currentCommunicationPoint within NSW_TIME_RTOL * max(1 s, |t|) of the
 * instance's own time t (which it sets to currentCommunicationPoint + h after every step, so
 * round-off never accumulates): a few ulps of a master's t0 + k h or t += h, and the 1 ns
 * rounding of integer-nanosecond masters, pass; a jump or a step back is an error. */
#define NSW_TIME_RTOL 1e-9
/* Scratch cells on the stack per FMI call (4 KiB); a model needing more uses its own. */
#define NSW_STACK_CELLS 512
#define NSW_ALIGN 64

/* One cell of scratch: room and alignment for a double, a pointer or a casadi_int. */
typedef union {
    double d;
    void *p;
    long long int i;
} NswCell;

typedef enum {
    ST_INSTANTIATED = 1,
    ST_INITIALIZATION = 2,
    ST_STEP_COMPLETE = 3,
    ST_TERMINATED = 4,
    ST_ERROR = 5
} SimState;

/* What may be copied into an FMU state snapshot: the simulation state proper. */
typedef struct {
    uint32_t magic;
    const NswModel *model;
    SimState state;
    double time;
    double *x, *u, *p; /* nx, nu, np + integration step */
} Snapshot;

struct NswInstance {
    /* Hot first, by cache line (64 bytes each on LP64): what every fmi2DoStep and every
     * exchange reads is in lines 0-1 (and the linear matrices' pointers in line 2), the
     * rest (host, name, start time, ...) after it, touched only at set-up and on errors:
     * thousands of instances then cost 2-3 header lines each per step instead of 5. */
    const NswModel *m;
    double *x, *u, *p, *y;
    double time;
    double stop_time;
    SimState state;
    int stop_time_defined;
    /* line 1 */
    int outputs_valid;   /* y (and, for a model with `correct`, corr) are those of x, u, p */
    int matrices_valid;
    int disc_valid;
    int npar;            /* np plus one for the integration step of ODE models */
    double disc_h;
    NswCell *own_work;   /* a Work of its own when work_cells > NSW_STACK_CELLS, else NULL */
    long long sz_arg, sz_res, sz_iw, sz_w; /* CasADi work sizes (largest over functions) */
    /* line 2: linear models: A, B, C, D (column major) and the exact discretisation */
    double *Ad, *Bd, *C, *D, *A, *B;
    double *corr;        /* discrete models with `correct`: its c (n_correct), else NULL */
    /* cold */
    NswHost host;
    char *name;
    int logging_on;
    double start_time;
    size_t work_cells;   /* cells of one Work */
    void *block;         /* the one allocation holding all of the above */
};
typedef struct NswInstance Instance;

/* Scratch of one FMI call (see the top of the file): carved from `cells`. */
typedef struct {
    double *k1, *k2, *k3, *k4, *xt; /* RK4 stages and stage state (nx each) */
    double *inv;                    /* ODE invariants (n_invariants), then held part (n_held) */
    double *M, *E, *T, *S;          /* linear models: (nx+nu)^2 each (T twice) for expm */
    const double **arg;             /* CasADi work */
    double **res;
    long long int *iw;
    double *w;
} Work;

/* ------------------------------------------------------------------------- logging */

static void nsw_vlog(const NswHost *host, const char *name, NswStatus status,
                     const char *category, const char *fmt, va_list ap) {
    char msg[1024];
    if (host == NULL || host->log == NULL) return;
    vsnprintf(msg, sizeof msg, fmt, ap);
    host->log(host, name ? name : "?", status, category, msg);
}

static void nsw_log(const Instance *c, NswStatus status, const char *category,
                    const char *fmt, ...) {
    va_list ap;
    if (c == NULL) return;
    if (status == NSW_OK && !c->logging_on) return;
    va_start(ap, fmt);
    nsw_vlog(&c->host, c->name, status, category, fmt, ap);
    va_end(ap);
}

void nsw_host_error(const NswHost *host, const char *instance_name, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    nsw_vlog(host, instance_name, NSW_ERROR, "logStatusError", fmt, ap);
    va_end(ap);
}

static NswStatus fail(Instance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    nsw_log(c, NSW_ERROR, "logStatusError", "%s", msg);
    c->state = ST_ERROR;
    return NSW_ERROR;
}

/* A refused call that leaves the instance usable (e.g. a query of the wrong kind). */
static NswStatus refuse(Instance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    nsw_log(c, NSW_ERROR, "logStatusError", "%s", msg);
    return NSW_ERROR;
}

static const char *state_name(SimState s) {
    switch (s) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step mode";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    }
    return "unknown";
}

/* 1 when the instance may take `fn` in its current state, else logs and returns 0. */
static int allowed(Instance *c, const char *fn, unsigned mask) {
    if (c == NULL) return 0;
    if (mask & (1u << c->state)) return 1;
    if (c->state == ST_ERROR) {
        refuse(c, "%s: not allowed after an error; %s", fn, c->host.recover_hint);
    } else {
        fail(c, "%s: not allowed in state '%s'", fn, state_name(c->state));
    }
    return 0;
}

#define M_INST (1u << ST_INSTANTIATED)
#define M_INIT (1u << ST_INITIALIZATION)
#define M_STEP (1u << ST_STEP_COMPLETE)
#define M_TERM (1u << ST_TERMINATED)
#define M_ERR (1u << ST_ERROR)

/* ------------------------------------------------------------------------ memory */

static void *nsw_alloc(const Instance *c, size_t n, size_t size) {
    if (n == 0) n = 1;
    if (c->host.alloc) return c->host.alloc(n, size);
    return calloc(n, size);
}

static void nsw_free(const Instance *c, void *ptr) {
    if (ptr == NULL) return;
    if (c->host.release) c->host.release(ptr);
    else free(ptr);
}

static void work_size(const NswFunction *f, long long *a, long long *r, long long *i,
                      long long *w) {
    long long sa = 0, sr = 0, si = 0, sw = 0;
    if (f->eval == NULL || f->work == NULL) return;
    f->work(&sa, &sr, &si, &sw);
    if (sa > *a) *a = sa;
    if (sr > *r) *r = sr;
    if (si > *i) *i = si;
    if (sw > *w) *w = sw;
}

/* Cells of one Work for instance c (each piece at least one cell). */
static size_t work_cells(const Instance *c) {
    size_t nx = (size_t)(c->m->nx > 0 ? c->m->nx : 1);
    size_t ni = (size_t)(c->m->n_invariants + c->m->n_held > 0 ? c->m->n_invariants + c->m->n_held : 1);
    size_t n = (size_t)(c->m->kind == NSW_KIND_LINEAR ? c->m->nx + c->m->nu : 0);
    return 5 * nx + ni + 5 * n * n + (size_t)c->sz_arg + (size_t)c->sz_res +
           (size_t)c->sz_iw + (size_t)c->sz_w + 8;
}

/* Lay a Work out over `stack` (NSW_STACK_CELLS cells) or, if too small, the instance's own. */
static Work bind_work(const Instance *c, NswCell *stack) {
    NswCell *cell = c->own_work ? c->own_work : stack;
    size_t nx = (size_t)(c->m->nx > 0 ? c->m->nx : 1);
    size_t ni = (size_t)(c->m->n_invariants + c->m->n_held > 0 ? c->m->n_invariants + c->m->n_held : 1);
    size_t n = (size_t)(c->m->kind == NSW_KIND_LINEAR ? c->m->nx + c->m->nu : 0);
    Work w;
    w.k1 = &cell->d; cell += nx;
    w.k2 = &cell->d; cell += nx;
    w.k3 = &cell->d; cell += nx;
    w.k4 = &cell->d; cell += nx;
    w.xt = &cell->d; cell += nx;
    w.inv = &cell->d; cell += ni;
    w.M = &cell->d; cell += n * n + 1;
    w.E = &cell->d; cell += n * n + 1;
    w.T = &cell->d; cell += 2 * n * n + 1;
    w.S = &cell->d; cell += n * n + 1;
    w.arg = (const double **)(void *)cell; cell += c->sz_arg + 1;
    w.res = (double **)(void *)cell; cell += c->sz_res + 1;
    w.iw = &cell->i; cell += c->sz_iw + 1;
    w.w = &cell->d;
    return w;
}

/* The RK4 vector loops in two lanes of doubles (GCC and Clang's vector extension: SSE2 on
 * x86-64, NEON on arm64).  Each lane makes exactly the scalar code's IEEE operations in the
 * same order, so the results are bit-identical; it halves the instructions of the loops,
 * a third of a quadcopter sub-step's (benchmarks/README.md).  Loads and stores go through
 * memcpy: the arrays need not be 16-byte aligned. */
#if defined(__GNUC__)
#define NSW_LANES 2
typedef double NswV2 __attribute__((vector_size(16)));
static NswV2 v2_load(const double *a) { NswV2 v; memcpy(&v, a, sizeof v); return v; }
static void v2_store(double *a, NswV2 v) { memcpy(a, &v, sizeof v); }
#else
#define NSW_LANES 1
#endif

/* 1 when every v[i] is finite: v[i] * 0 is +-0 for a finite v[i] and NaN for an infinite
 * or NaN one, and a sum of +-0 is +-0 (== 0) while NaN poisons it. */
static int all_finite(const double *v, int n) {
    double z = 0.0;
    int i = 0;
#if NSW_LANES == 2
    NswV2 zv = {0.0, 0.0};
    for (; i + 2 <= n; i += 2) zv += v2_load(v + i) * 0.0;
    z = zv[0] + zv[1];
#endif
    for (; i < n; i++) z += v[i] * 0.0;
    return z == 0.0;
}

/* out[i] = x[i] + a * k[i] (out must not alias x or k). */
static void rk4_stage_state(double *out, const double *x, double a, const double *k, int n) {
    int i = 0;
#if NSW_LANES == 2
    for (; i + 2 <= n; i += 2) v2_store(out + i, v2_load(x + i) + a * v2_load(k + i));
#endif
    for (; i < n; i++) out[i] = x[i] + a * k[i];
}

/* x[i] += a * (k1[i] + 2 k2[i] + 2 k3[i] + k4[i]), summed left to right. */
static void rk4_combine(double *x, double a, const double *k1, const double *k2,
                        const double *k3, const double *k4, int n) {
    int i = 0;
#if NSW_LANES == 2
    for (; i + 2 <= n; i += 2)
        v2_store(x + i, v2_load(x + i) + a * (v2_load(k1 + i) + 2.0 * v2_load(k2 + i) +
                                              2.0 * v2_load(k3 + i) + v2_load(k4 + i)));
#endif
    for (; i < n; i++) x[i] += a * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* ----------------------------------------------------------------- model calls */

static int call1(const Work *w, const NswFunction *f, const double *a0, const double *a1,
                 const double *a2, const double *a3, double *r0) {
    w->arg[0] = a0;
    w->arg[1] = a1;
    w->arg[2] = a2;
    w->arg[3] = a3;
    w->res[0] = r0;
    return f->eval(w->arg, w->res, w->iw, w->w, 0);
}

static int eval_matrices(Instance *c, const Work *w) {
    const NswModel *m = c->m;
    if (c->matrices_valid) return 0;
    w->arg[0] = c->p;
    w->res[0] = c->A;
    w->res[1] = c->B;
    w->res[2] = c->C;
    w->res[3] = c->D;
    if (m->matrices.eval(w->arg, w->res, w->iw, w->w, 0) != 0) return -1;
    if (!all_finite(c->A, m->nx * m->nx) || !all_finite(c->B, m->nx * m->nu) ||
        !all_finite(c->C, m->ny * m->nx) || !all_finite(c->D, m->ny * m->nu))
        return -2;
    c->matrices_valid = 1;
    c->disc_valid = 0;
    return 0;
}

static int apply_projection(Instance *c, const Work *w) {
    if (c->m->project.eval == NULL) return 0;
    memcpy(w->xt, c->x, sizeof(double) * (size_t)c->m->nx);
    w->arg[0] = w->xt;
    w->res[0] = c->x;
    return c->m->project.eval(w->arg, w->res, w->iw, w->w, 0);
}

/* x = init(p) (projected): the state during initialization and after it. */
static NswStatus compute_initial_state(Instance *c, const Work *w, const char *fn) {
    if (c->m->kind == NSW_KIND_STATIC) return NSW_OK; /* no state */
    if (call1(w, &c->m->init, c->p, NULL, NULL, NULL, c->x) != 0 ||
        apply_projection(c, w) != 0)
        return fail(c, "%s: evaluating the initial state failed", fn);
    if (!all_finite(c->x, c->m->nx))
        return fail(c, "%s: the initial state computed from the parameters is not finite", fn);
    return NSW_OK;
}

static NswStatus compute_outputs(Instance *c, const char *fn) {
    const NswModel *m = c->m;
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    int i, j;
    if (c->outputs_valid) return NSW_OK;
    w = bind_work(c, stack);
    if (c->state == ST_INITIALIZATION) {
        NswStatus s = compute_initial_state(c, &w, fn);
        if (s != NSW_OK) return s;
    }
    if (m->kind == NSW_KIND_LINEAR) {
        int rc = eval_matrices(c, &w);
        if (rc != 0)
            return fail(c, "%s: the realisation matrices computed from the parameters are %s",
                        fn, rc == -2 ? "not finite" : "not computable");
        for (i = 0; i < m->ny; i++) {
            double acc = 0.0;
            for (j = 0; j < m->nx; j++) acc += c->C[i + j * m->ny] * c->x[j];
            for (j = 0; j < m->nu; j++) acc += c->D[i + j * m->ny] * c->u[j];
            c->y[i] = acc;
        }
    } else if ((m->n_correct > 0 && call1(&w, &m->correct, c->x, c->u, c->p, NULL, c->corr) != 0) ||
               call1(&w, &m->output, m->kind == NSW_KIND_STATIC ? &c->time : c->x, c->u, c->p,
                     c->corr, c->y) != 0) {
        return fail(c, "%s: evaluating the outputs failed", fn);
    }
    if (!all_finite(c->y, m->ny)) return fail(c, "%s: an output is not finite", fn);
    c->outputs_valid = 1;
    return NSW_OK;
}

/* ------------------------------------------------------ exact discretisation (ZOH) */

static double norm1(const double *a, int n) {
    double best = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++) s += fabs(a[i + j * n]);
        if (s > best) best = s;
    }
    return best;
}

/* out = a * b for n x n column-major matrices (out must not alias a or b). */
static void matmul(const double *a, const double *b, double *out, int n) {
    int i, j, k;
    for (j = 0; j < n; j++) {
        for (i = 0; i < n; i++) out[i + j * n] = 0.0;
        for (k = 0; k < n; k++) {
            double bkj = b[k + j * n];
            if (bkj == 0.0) continue;
            for (i = 0; i < n; i++) out[i + j * n] += a[i + k * n] * bkj;
        }
    }
}

/* E = expm(M) by scaling and squaring: ||M / 2^s||_1 <= 1/2, Taylor series to round-off,
 * then s squarings.  T and S are n x n scratch. */
static void expm(const double *M, double *E, double *T, double *S, int n) {
    double nrm = norm1(M, n), scale;
    int s = 0, k, i, nn = n * n;
    if (nrm > 0.5) s = (int)ceil(log2(nrm / 0.5));
    if (s > 1000) s = 1000;
    scale = ldexp(1.0, -s);
    for (i = 0; i < nn; i++) {
        S[i] = M[i] * scale; /* S holds the scaled matrix A */
        T[i] = S[i];         /* current Taylor term A^k / k! */
        E[i] = S[i];
    }
    for (i = 0; i < n; i++) E[i + i * n] += 1.0;
    for (k = 2; k <= NSW_TAYLOR_TERMS; k++) {
        double *U = T + nn; /* T has room for two n x n blocks */
        matmul(T, S, U, n);
        for (i = 0; i < nn; i++) T[i] = U[i] / (double)k;
        for (i = 0; i < nn; i++) E[i] += T[i];
        if (norm1(T, n) <= 1e-17 * norm1(E, n)) break;
    }
    for (k = 0; k < s; k++) {
        matmul(E, E, T, n);
        memcpy(E, T, sizeof(double) * (size_t)nn);
    }
}

static int discretise(Instance *c, const Work *w, double h) {
    const NswModel *m = c->m;
    int nx = m->nx, nu = m->nu, n = nx + nu, i, j;
    if (c->disc_valid && c->disc_h == h) return 0;
    memset(w->M, 0, sizeof(double) * (size_t)(n * n));
    for (j = 0; j < nx; j++)
        for (i = 0; i < nx; i++) w->M[i + j * n] = c->A[i + j * nx] * h;
    for (j = 0; j < nu; j++)
        for (i = 0; i < nx; i++) w->M[i + (nx + j) * n] = c->B[i + j * nx] * h;
    expm(w->M, w->E, w->T, w->S, n);
    for (j = 0; j < nx; j++)
        for (i = 0; i < nx; i++) c->Ad[i + j * nx] = w->E[i + j * n];
    for (j = 0; j < nu; j++)
        for (i = 0; i < nx; i++) c->Bd[i + j * nx] = w->E[i + (nx + j) * n];
    if (!all_finite(c->Ad, nx * nx) || !all_finite(c->Bd, nx * nu)) return -1;
    c->disc_h = h;
    c->disc_valid = 1;
    return 0;
}

static NswStatus step_linear(Instance *c, const Work *w, const char *fn, double h) {
    const NswModel *m = c->m;
    int i, j;
    int rc = eval_matrices(c, w);
    if (rc != 0) return fail(c, "%s: the realisation matrices are not finite", fn);
    if (discretise(c, w, h) != 0)
        return fail(c, "%s: the exact discretisation for h = %g s is not finite", fn, h);
    for (i = 0; i < m->nx; i++) {
        double acc = 0.0;
        for (j = 0; j < m->nx; j++) acc += c->Ad[i + j * m->nx] * c->x[j];
        for (j = 0; j < m->nu; j++) acc += c->Bd[i + j * m->nx] * c->u[j];
        w->xt[i] = acc;
    }
    memcpy(c->x, w->xt, sizeof(double) * (size_t)m->nx);
    return NSW_OK;
}

/* ------------------------------------------------------------ discrete models */

static NswStatus step_discrete(Instance *c, const Work *w, const char *fn, double h) {
    const NswModel *m = c->m;
    if (m->n_correct > 0 && !c->outputs_valid &&
        call1(w, &m->correct, c->x, c->u, c->p, NULL, c->corr) != 0)
        return fail(c, "%s: evaluating the update failed", fn);
    w->arg[4] = c->corr; /* update's fifth argument (c) when the model has `correct` */
    if (call1(w, &m->update, c->x, c->u, c->p, &h, w->xt) != 0)
        return fail(c, "%s: evaluating the update failed", fn);
    if (!all_finite(w->xt, m->nx)) return fail(c, "%s: the updated state is not finite", fn);
    memcpy(c->x, w->xt, sizeof(double) * (size_t)m->nx);
    return NSW_OK;
}

/* ------------------------------------------------------------------ seeded noise */

/* SplitMix64 (Steele, Lea & Flood 2014) at index i of the stream with key k. */
static uint64_t splitmix64(uint64_t k, uint64_t i) {
    uint64_t z = k + (i + 1u) * 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static double open_unit(uint64_t r) { return ((double)(r >> 11) + 0.5) * 0x1.0p-53; }

/* 1 when the seed parameter holds an integer in [0, 2^53). */
static int valid_seed(double s) { return s >= 0.0 && s < 9007199254740992.0 && s == floor(s); }

/* The noise samples of the step just taken (h > 0): N(0, 1/h) each, then counter + 1. */
static void draw_noise(Instance *c, double h) {
    const NswModel *m = c->m;
    uint64_t key = splitmix64((uint64_t)c->p[m->noise_seed], 0x6e6f697365ull); /* "noise" */
    uint64_t n = (uint64_t)c->x[m->noise_counter];
    double root_h = sqrt(h); /* the same value in every draw: once per step */
    int j;
    for (j = 0; j < m->noise_count; j++) {
        uint64_t i = 2u * (n * (uint64_t)m->noise_count + (uint64_t)j);
        double u1 = open_unit(splitmix64(key, i)), u2 = open_unit(splitmix64(key, i + 1u));
        c->x[m->noise_first + j] =
            sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2) / root_h;
    }
    c->x[m->noise_counter] = (double)(n + 1u);
}

/* ------------------------------------------------------------------------- RK4 */

/* One RK4 sub-step; w->inv holds the ODE invariants of the step's inputs (if any), then
 * the part of the held states (if any): evaluated here, at the sub-step's start state. */
static int rk4_substep(Instance *c, const Work *w, double dt) {
    const NswModel *m = c->m;
    const double *inv = m->n_invariants + m->n_held > 0 ? w->inv : NULL;
    double *x = c->x, *xt = w->xt, *k1 = w->k1, *k2 = w->k2, *k3 = w->k3, *k4 = w->k4;
    int nx = m->nx;
    int nm = m->nx_moving, i;
    if (m->n_held > 0 && call1(w, &m->ode_held, x, c->u, c->p, w->inv, w->inv + m->n_invariants) != 0)
        return -1;
    /* x + 0.5 * dt * k is x + (0.5 * dt) * k in C's left-to-right order: the same bits.
     * States from nm on have k = +0.0 in every stage: x + a * 0.0 (a > 0) is x + 0.0 in each
     * stage state and at the combination (-0.0 becomes +0.0): set once, the loops skip them. */
    if (call1(w, &m->ode, x, c->u, c->p, inv, k1) != 0) return -1;
    rk4_stage_state(xt, x, 0.5 * dt, k1, nm);
    for (i = nm; i < nx; i++) xt[i] = x[i] + 0.0;
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k2) != 0) return -1;
    rk4_stage_state(xt, x, 0.5 * dt, k2, nm);
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k3) != 0) return -1;
    rk4_stage_state(xt, x, dt, k3, nm);
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k4) != 0) return -1;
    rk4_combine(x, dt / 6.0, k1, k2, k3, k4, nm);
    if (nx > nm) memcpy(x + nm, xt + nm, sizeof(double) * (size_t)(nx - nm));
    return apply_projection(c, w);
}

/* The discrete update of an ODE model after a sub-step of dt (none: nothing to do). */
static int apply_update(Instance *c, const Work *w, double dt) {
    const NswModel *m = c->m;
    if (m->update.eval == NULL) return 0;
    if (call1(w, &m->update, c->x, c->u, c->p, &dt, w->xt) != 0) return -1;
    memcpy(c->x, w->xt, sizeof(double) * (size_t)m->nx);
    return 0;
}

static NswStatus step_ode(Instance *c, const Work *w, const char *fn, double t0, double h) {
    const NswModel *m = c->m;
    double h_int = c->p[m->np];
    double q = h / h_int;
    long long n, k;
    if (!(q < (double)NSW_MAX_SUBSTEPS))
        return fail(c, "%s: h = %g s needs more than %lld sub-steps of %g s", fn, h,
                    NSW_MAX_SUBSTEPS, h_int);
    /* n sub-steps: n - 1 of h_int and a last one of h - (n - 1) h_int in (0, h_int]. */
    n = (long long)ceil(q - 1e-9);
    if (n < 1) n = 1;
    if (m->update.eval != NULL && fabs(q - (double)n) > 1e-9 * q)
        return fail(c, "%s: h = %.17g s must be a whole multiple of integration_step = "
                       "%g s (this model's discrete update runs once per sub-step)", fn, h, h_int);
    /* The inputs are held over the step: their part of the ODE once, not in every stage. */
    if (m->n_invariants > 0 &&
        call1(w, &m->ode_invariants, c->u, c->p, NULL, NULL, w->inv) != 0)
        return fail(c, "%s: evaluating the model failed at t = %.17g s", fn, t0);
    for (k = 0; k < n; k++) {
        double dt = (k + 1 < n) ? h_int : h - (double)(n - 1) * h_int;
        if (rk4_substep(c, w, dt) != 0 || apply_update(c, w, dt) != 0)
            return fail(c, "%s: evaluating the model failed near t = %.17g s", fn,
                        t0 + (double)k * h_int);
        if (!all_finite(c->x, m->nx))
            return fail(c, "%s: the state became non-finite near t = %.17g s", fn,
                        t0 + (double)k * h_int);
    }
    return NSW_OK;
}

/* --------------------------------------------------------------- instance set-up */

static void load_defaults(Instance *c) {
    const NswModel *m = c->m;
    memcpy(c->u, m->input_start, sizeof(double) * (size_t)m->nu);
    memcpy(c->p, m->parameter_start, sizeof(double) * (size_t)m->np);
    if (m->has_integration_step) c->p[m->np] = m->integration_step_start;
    memset(c->x, 0, sizeof(double) * (size_t)m->nx);
    c->state = ST_INSTANTIATED;
    c->time = 0.0;
    c->start_time = 0.0;
    c->stop_time = 0.0;
    c->stop_time_defined = 0;
    c->matrices_valid = 0;
    c->disc_valid = 0;
    c->outputs_valid = 0;
}

static void free_instance(Instance *c) {
    void (*fr)(void *) = c->host.release;
    void *block = c->block;
    if (fr) fr(block);
    else free(block);
}

/* Hand out n doubles (at least one) at *at and advance it. */
static double *carve(double **at, size_t n) {
    double *out = *at;
    *at += n ? n : 1;
    return out;
}

/* The instance of model m in one cache-line aligned allocation (zeroed, arrays laid out,
 * the name copied), or NULL when out of memory. */
static Instance *new_instance(const NswModel *m, const NswHost *host,
                              const char *name) {
    long long sa = 4, sr = 4, si = 0, sw = 0;
    size_t nx = (size_t)m->nx, nu = (size_t)m->nu, ny = (size_t)m->ny;
    size_t npar = (size_t)m->np + (m->has_integration_step ? 1 : 0);
    size_t head = (sizeof(Instance) + NSW_ALIGN - 1) / NSW_ALIGN * NSW_ALIGN;
    size_t doubles = nx + nu + npar + ny + 4, cells, len = strlen(name), bytes;
    Instance probe, *c;
    void *block;
    double *at;
    work_size(&m->ode, &sa, &sr, &si, &sw);
    work_size(&m->ode_invariants, &sa, &sr, &si, &sw);
    work_size(&m->ode_held, &sa, &sr, &si, &sw);
    work_size(&m->output, &sa, &sr, &si, &sw);
    work_size(&m->init, &sa, &sr, &si, &sw);
    work_size(&m->project, &sa, &sr, &si, &sw);
    work_size(&m->matrices, &sa, &sr, &si, &sw);
    work_size(&m->update, &sa, &sr, &si, &sw);
    work_size(&m->correct, &sa, &sr, &si, &sw);
    memset(&probe, 0, sizeof probe);
    probe.m = m;
    probe.sz_arg = sa, probe.sz_res = sr, probe.sz_iw = si, probe.sz_w = sw;
    cells = work_cells(&probe);
    if (m->kind == NSW_KIND_LINEAR) doubles += 2 * nx * nx + 2 * nx * nu + ny * nx + ny * nu + 6;
    if (cells > NSW_STACK_CELLS) doubles += cells; /* NswCell is the size of a double */
    doubles += (size_t)m->n_correct;
    bytes = NSW_ALIGN + head + doubles * sizeof(NswCell) + len + 1;
    block = host->alloc ? host->alloc(1, bytes) : calloc(1, bytes);
    if (block == NULL) return NULL;
    memset(block, 0, bytes);
    c = (Instance *)(void *)((char *)block +
                             (NSW_ALIGN - (size_t)((uintptr_t)block % NSW_ALIGN)) % NSW_ALIGN);
    *c = probe;
    c->block = block;
    c->host = *host;
    c->npar = (int)npar;
    c->work_cells = cells;
    at = (double *)(void *)((char *)c + head);
    /* hot data first: what every step and every exchange touches */
    c->x = carve(&at, nx);
    c->u = carve(&at, nu);
    if (m->kind == NSW_KIND_LINEAR) {
        /* a step reads x, u, Ad, Bd; an output read x, u, C, D; p, A and B only when the
         * parameters change */
        c->Ad = carve(&at, nx * nx);
        c->Bd = carve(&at, nx * nu);
        c->y = carve(&at, ny);
        c->C = carve(&at, ny * nx);
        c->D = carve(&at, ny * nu);
        c->p = carve(&at, npar);
        c->A = carve(&at, nx * nx);
        c->B = carve(&at, nx * nu);
    } else {
        c->p = carve(&at, npar);
        c->y = carve(&at, ny);
    }
    if (m->n_correct > 0) c->corr = carve(&at, (size_t)m->n_correct);
    if (cells > NSW_STACK_CELLS) c->own_work = (NswCell *)(void *)carve(&at, cells);
    c->name = (char *)at;
    memcpy(c->name, name, len + 1);
    return c;
}

/* ===================================================================== core API */

NswInstance *nsw_instantiate(const NswHost *host, const char *name, int logging_on) {
    Instance *c = new_instance(&nsw_model, host, name);
    if (c == NULL) return NULL;
    c->logging_on = logging_on;
    load_defaults(c);
    return c;
}

void nsw_free_instance(NswInstance *c) {
    if (c) free_instance(c);
}

const NswModel *nsw_model_of(const NswInstance *c) { return c->m; }

NswStatus nsw_refuse(NswInstance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return refuse(c, "%s", msg);
}

void nsw_info(const NswInstance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    nsw_log(c, NSW_OK, "logAll", "%s", msg);
}

NswStatus nsw_set_debug_logging(NswInstance *c, const char *fn, int logging_on,
                                size_t n_categories, const char *const categories[]) {
    static const char *const known[] = {"logStatusError", "logStatusWarning", "logAll"};
    size_t i, j;
    if (n_categories > 0 && categories == NULL)
        return refuse(c, "%s: categories is NULL but nCategories = %zu", fn, n_categories);
    for (i = 0; i < n_categories; i++) {
        int ok = 0;
        for (j = 0; j < sizeof known / sizeof known[0]; j++)
            if (categories[i] && strcmp(categories[i], known[j]) == 0) ok = 1;
        if (!ok)
            return refuse(c, "%s: unknown log category '%s'", fn,
                          categories[i] ? categories[i] : "(null)");
    }
    c->logging_on = logging_on;
    return NSW_OK;
}

NswStatus nsw_setup_experiment(NswInstance *c, const char *fn, double start_time,
                               int stop_time_defined, double stop_time) {
    if (!allowed(c, fn, M_INST)) return NSW_ERROR;
    if (!isfinite(start_time))
        return fail(c, "%s: startTime must be finite (got %g)", fn, start_time);
    if (stop_time_defined && !(stop_time >= start_time))
        return fail(c, "%s: stopTime must be >= startTime (got %g < %g)", fn, stop_time,
                    start_time);
    c->start_time = start_time;
    c->time = start_time;
    c->stop_time_defined = stop_time_defined ? 1 : 0;
    c->stop_time = stop_time;
    return NSW_OK;
}

NswStatus nsw_enter_initialization(NswInstance *c, const char *fn) {
    if (!allowed(c, fn, M_INST)) return NSW_ERROR;
    c->state = ST_INITIALIZATION;
    c->outputs_valid = 0;
    return NSW_OK;
}

NswStatus nsw_exit_initialization(NswInstance *c, const char *fn) {
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    NswStatus s;
    if (!allowed(c, fn, M_INIT)) return NSW_ERROR;
    w = bind_work(c, stack);
    if (c->m->has_integration_step && !(c->p[c->m->np] > 0.0))
        return fail(c, "%s: 'integration_step' must be > 0 (got %g)", fn, c->p[c->m->np]);
    if (c->m->kind == NSW_KIND_ODE && c->m->update.eval != NULL &&
        c->p[c->m->np] != c->m->integration_step_start)
        return fail(c, "%s: 'integration_step' of %s is fixed at %g s (the period of its "
                       "discrete update; got %g)", fn, c->m->model_identifier,
                    c->m->integration_step_start, c->p[c->m->np]);
    if (c->m->noise_count > 0 && !valid_seed(c->p[c->m->noise_seed]))
        return fail(c, "%s: '%s' must be an integer in [0, 2^53) (got %.17g)", fn,
                    c->m->parameter_names[c->m->noise_seed], c->p[c->m->noise_seed]);
    if (c->m->kind == NSW_KIND_LINEAR) {
        int rc = eval_matrices(c, &w);
        if (rc != 0)
            return fail(c, "%s: the realisation matrices are %s", fn,
                        rc == -2 ? "not finite" : "not computable");
    }
    s = compute_initial_state(c, &w, fn);
    if (s != NSW_OK) return s;
    c->state = ST_STEP_COMPLETE;
    c->outputs_valid = 0;
    return NSW_OK;
}

NswStatus nsw_terminate(NswInstance *c, const char *fn) {
    if (!allowed(c, fn, M_STEP)) return NSW_ERROR;
    c->state = ST_TERMINATED;
    return NSW_OK;
}

void nsw_reset(NswInstance *c) { load_defaults(c); }

/* --------------------------------------------------------------- get / set Real */

static const char *vr_name(const Instance *c, unsigned int vr) {
    const NswModel *m = c->m;
    unsigned nu = (unsigned)m->nu, ny = (unsigned)m->ny, np = (unsigned)m->np;
    if (vr < nu) return m->input_names[vr];
    if (vr < nu + ny) return m->output_names[vr - nu];
    if (vr < nu + ny + np) return m->parameter_names[vr - nu - ny];
    if (m->has_integration_step && vr == nu + ny + np) return "integration_step";
    if (c->host.time_vr >= 0 && vr == (unsigned)c->host.time_vr) return "time";
    return NULL;
}

NswStatus nsw_get_real(NswInstance *c, const char *fn, const unsigned int vr[], size_t nvr,
                       double value[]) {
    const NswModel *m;
    size_t i;
    if (!allowed(c, fn, M_INIT | M_STEP | M_TERM | M_ERR)) return NSW_ERROR;
    m = c->m;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(c, "%s: vr or value is NULL with nvr = %zu", fn, nvr);
    for (i = 0; i < nvr; i++) {
        unsigned int r = vr[i];
        if (vr_name(c, r) == NULL)
            return fail(c, "%s: no %s variable has value reference %u", fn, c->host.real_type, r);
        if (r < (unsigned)m->nu) {
            value[i] = c->u[r];
        } else if (r < (unsigned)(m->nu + m->ny)) {
            NswStatus s = compute_outputs(c, fn);
            if (s != NSW_OK) return s;
            value[i] = c->y[r - m->nu];
        } else if (c->host.time_vr >= 0 && r == (unsigned)c->host.time_vr) {
            value[i] = c->time;
        } else {
            value[i] = c->p[r - m->nu - m->ny];
        }
    }
    return NSW_OK;
}

NswStatus nsw_set_real(NswInstance *c, const char *fn, const unsigned int vr[], size_t nvr,
                       const double value[]) {
    const NswModel *m;
    size_t i;
    if (!allowed(c, fn, M_INST | M_INIT | M_STEP)) return NSW_ERROR;
    m = c->m;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(c, "%s: vr or value is NULL with nvr = %zu", fn, nvr);
    /* Check every value first: a refused call changes nothing. */
    for (i = 0; i < nvr; i++) {
        unsigned int r = vr[i];
        const char *name = vr_name(c, r);
        if (name == NULL)
            return fail(c, "%s: no %s variable has value reference %u", fn, c->host.real_type, r);
        if (c->host.time_vr >= 0 && r == (unsigned)c->host.time_vr)
            return fail(c, "%s: 'time' is the independent variable and cannot be set", fn);
        if (r >= (unsigned)m->nu && r < (unsigned)(m->nu + m->ny))
            return fail(c, "%s: '%s' is an output and cannot be set", fn, name);
        if (r >= (unsigned)(m->nu + m->ny) && c->state == ST_STEP_COMPLETE)
            return fail(c, "%s: '%s' is a fixed parameter, settable only before %s", fn, name,
                        c->host.exit_init_name);
        if (!isfinite(value[i]))
            return fail(c, "%s: '%s' must be finite (got %g)", fn, name, value[i]);
        if (m->has_integration_step && r == (unsigned)(m->nu + m->ny + m->np) &&
            !(value[i] > 0.0))
            return fail(c, "%s: 'integration_step' must be > 0 (got %g)", fn, value[i]);
    }
    for (i = 0; i < nvr; i++) {
        unsigned int r = vr[i];
        if (r < (unsigned)m->nu) {
            c->u[r] = value[i];
        } else {
            c->p[r - m->nu - m->ny] = value[i];
            c->matrices_valid = 0;
        }
    }
    if (nvr > 0) c->outputs_valid = 0;
    return NSW_OK;
}

NswStatus nsw_no_variables(NswInstance *c, const char *fn, const char *kind,
                           const unsigned int vr[], size_t nvr) {
    if (nvr == 0) return NSW_OK;
    return fail(c, "%s: %s has no %s variables (value reference %u)", fn,
                c->m->model_identifier, kind, vr ? vr[0] : 0u);
}

/* ------------------------------------------------------------------------ step */

NswStatus nsw_do_step(NswInstance *c, const char *fn, double t0, double h) {
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    NswStatus s;
    if (!allowed(c, fn, M_STEP)) return NSW_ERROR;
    if (!isfinite(t0)) return fail(c, "%s: currentCommunicationPoint is not finite", fn);
    if (!(h > 0.0) || !isfinite(h))
        return fail(c, "%s: communicationStepSize must be > 0 and finite (got %g)", fn, h);
    if (fabs(t0 - c->time) > NSW_TIME_RTOL * fmax(1.0, fabs(c->time)))
        return fail(c, "%s: currentCommunicationPoint = %.17g s but the instance is at "
                       "t = %.17g s (a %s of %.3g s; tolerance %.3g s)",
                    fn, t0, c->time, t0 > c->time ? "jump forward" : "step back",
                    fabs(t0 - c->time), NSW_TIME_RTOL * fmax(1.0, fabs(c->time)));
    if (c->stop_time_defined && t0 + h > c->stop_time * (1.0 + 1e-12) + 1e-12)
        return fail(c, "%s: t + h = %.17g s is beyond stopTime = %.17g s", fn, t0 + h,
                    c->stop_time);
    w = bind_work(c, stack);
    if (c->m->kind == NSW_KIND_LINEAR) s = step_linear(c, &w, fn, h);
    else if (c->m->kind == NSW_KIND_STATIC) s = NSW_OK; /* nothing to integrate */
    else if (c->m->kind == NSW_KIND_DISCRETE) s = step_discrete(c, &w, fn, h);
    else s = step_ode(c, &w, fn, t0, h);
    if (s != NSW_OK) return s;
    if (c->m->noise_count > 0) draw_noise(c, h);
    c->time = t0 + h;
    c->outputs_valid = 0;
    return NSW_OK;
}

double nsw_time(const NswInstance *c) { return c->time; }

/* ------------------------------------------------------------------ FMU state */

static Snapshot *new_snapshot(Instance *c) {
    Snapshot *s = nsw_alloc(c, 1, sizeof(Snapshot));
    if (s == NULL) return NULL;
    memset(s, 0, sizeof *s);
    s->x = nsw_alloc(c, (size_t)c->m->nx, sizeof(double));
    s->u = nsw_alloc(c, (size_t)c->m->nu, sizeof(double));
    s->p = nsw_alloc(c, (size_t)c->npar, sizeof(double));
    if (!s->x || !s->u || !s->p) {
        nsw_free(c, s->x);
        nsw_free(c, s->u);
        nsw_free(c, s->p);
        nsw_free(c, s);
        return NULL;
    }
    s->magic = NSW_SNAPSHOT_MAGIC;
    s->model = c->m;
    return s;
}

static void delete_snapshot(Instance *c, Snapshot *s) {
    if (s == NULL) return;
    s->magic = 0;
    nsw_free(c, s->x);
    nsw_free(c, s->u);
    nsw_free(c, s->p);
    nsw_free(c, s);
}

static int valid_snapshot(const Instance *c, const Snapshot *s) {
    return s != NULL && s->magic == NSW_SNAPSHOT_MAGIC && s->model == c->m;
}

NswStatus nsw_get_state(NswInstance *c, const char *fn, void **state) {
    Snapshot *s;
    if (!allowed(c, fn, M_INST | M_INIT | M_STEP | M_TERM)) return NSW_ERROR;
    if (state == NULL) return fail(c, "%s: FMUstate is NULL", fn);
    s = (Snapshot *)*state;
    if (s != NULL && !valid_snapshot(c, s))
        return fail(c, "%s: *FMUstate is not a state of this FMU", fn);
    if (s == NULL) s = new_snapshot(c);
    if (s == NULL) return fail(c, "%s: out of memory", fn);
    s->state = c->state;
    s->time = c->time;
    memcpy(s->x, c->x, sizeof(double) * (size_t)c->m->nx);
    memcpy(s->u, c->u, sizeof(double) * (size_t)c->m->nu);
    memcpy(s->p, c->p, sizeof(double) * (size_t)c->npar);
    *state = s;
    return NSW_OK;
}

NswStatus nsw_set_state(NswInstance *c, const char *fn, const void *state) {
    const Snapshot *s = (const Snapshot *)state;
    if (!allowed(c, fn, M_INST | M_INIT | M_STEP | M_TERM | M_ERR)) return NSW_ERROR;
    if (!valid_snapshot(c, s)) return fail(c, "%s: not a state of this FMU", fn);
    c->state = s->state;
    c->time = s->time;
    memcpy(c->x, s->x, sizeof(double) * (size_t)c->m->nx);
    memcpy(c->u, s->u, sizeof(double) * (size_t)c->m->nu);
    memcpy(c->p, s->p, sizeof(double) * (size_t)c->npar);
    c->matrices_valid = 0;
    c->disc_valid = 0;
    c->outputs_valid = 0;
    return NSW_OK;
}

NswStatus nsw_free_state(NswInstance *c, const char *fn, void **state) {
    if (state == NULL || *state == NULL) return NSW_OK;
    if (!valid_snapshot(c, (Snapshot *)*state)) return fail(c, "%s: not a state of this FMU", fn);
    delete_snapshot(c, (Snapshot *)*state);
    *state = NULL;
    return NSW_OK;
}

/* Serialized layout: int32 magic, version, nx, nu, npar, state; then doubles time, x, u, p
 * (the same bytes from the FMI 2.0 and the FMI 3.0 FMU of a model). */
static size_t serial_size(const Instance *c) {
    return 6 * sizeof(int32_t) +
           sizeof(double) * (size_t)(1 + c->m->nx + c->m->nu + c->npar);
}

NswStatus nsw_serialized_size(NswInstance *c, const char *fn, const void *state, size_t *size) {
    if (size == NULL || !valid_snapshot(c, (const Snapshot *)state))
        return refuse(c, "%s: invalid FMU state or size pointer", fn);
    *size = serial_size(c);
    return NSW_OK;
}

NswStatus nsw_serialize(NswInstance *c, const char *fn, const void *state, unsigned char *out,
                        size_t size) {
    const Snapshot *s = (const Snapshot *)state;
    int32_t head[6];
    if (!valid_snapshot(c, s) || out == NULL)
        return refuse(c, "%s: invalid FMU state or buffer", fn);
    if (size < serial_size(c))
        return refuse(c, "%s: buffer of %zu bytes, %zu needed", fn, size, serial_size(c));
    head[0] = (int32_t)NSW_SNAPSHOT_MAGIC;
    head[1] = NSW_SERIAL_VERSION;
    head[2] = c->m->nx;
    head[3] = c->m->nu;
    head[4] = c->npar;
    head[5] = (int32_t)s->state;
    memcpy(out, head, sizeof head);
    out += sizeof head;
    memcpy(out, &s->time, sizeof(double));
    out += sizeof(double);
    memcpy(out, s->x, sizeof(double) * (size_t)c->m->nx);
    out += sizeof(double) * (size_t)c->m->nx;
    memcpy(out, s->u, sizeof(double) * (size_t)c->m->nu);
    out += sizeof(double) * (size_t)c->m->nu;
    memcpy(out, s->p, sizeof(double) * (size_t)c->npar);
    return NSW_OK;
}

NswStatus nsw_deserialize(NswInstance *c, const char *fn, const unsigned char *in, size_t size,
                          void **state) {
    int32_t head[6];
    Snapshot *s;
    if (in == NULL || state == NULL)
        return refuse(c, "%s: NULL buffer or FMUstate pointer", fn);
    if (size != serial_size(c))
        return refuse(c, "%s: %zu bytes given, %zu expected", fn, size, serial_size(c));
    memcpy(head, in, sizeof head);
    if (head[0] != (int32_t)NSW_SNAPSHOT_MAGIC || head[1] != NSW_SERIAL_VERSION ||
        head[2] != c->m->nx || head[3] != c->m->nu || head[4] != c->npar ||
        head[5] < ST_INSTANTIATED || head[5] > ST_TERMINATED)
        return refuse(c, "%s: not a serialized state of %s", fn, c->m->model_identifier);
    s = new_snapshot(c);
    if (s == NULL) return refuse(c, "%s: out of memory", fn);
    in += sizeof head;
    s->state = (SimState)head[5];
    memcpy(&s->time, in, sizeof(double));
    in += sizeof(double);
    memcpy(s->x, in, sizeof(double) * (size_t)c->m->nx);
    in += sizeof(double) * (size_t)c->m->nx;
    memcpy(s->u, in, sizeof(double) * (size_t)c->m->nu);
    in += sizeof(double) * (size_t)c->m->nu;
    memcpy(s->p, in, sizeof(double) * (size_t)c->npar);
    if (!isfinite(s->time) || !all_finite(s->x, c->m->nx) || !all_finite(s->u, c->m->nu) ||
        !all_finite(s->p, c->npar)) {
        delete_snapshot(c, s);
        return refuse(c, "%s: the serialized state holds non-finite values", fn);
    }
    *state = s;
    return NSW_OK;
}
