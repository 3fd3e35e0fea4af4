/* niswarm_fmi2.c: generic FMI 2.0 Co-Simulation wrapper of niswarm (hand-written).
 *
 * One wrapper for every model: the model itself is the constant table `nsw_model`
 * (niswarm_model.h) generated next to the CasADi C code.  Two kinds of model:
 *
 *  - NSW_KIND_ODE: fmi2DoStep integrates x' = ode(x, u, p) with fixed RK4 sub-steps of
 *    the parameter `integration_step`; an integer number of sub-steps per communication
 *    step, the last one shortened so that it lands exactly on the communication point.
 *  - NSW_KIND_LINEAR: x' = A x + B u is discretised exactly for the communication step
 *    h that fmi2DoStep receives (matrix exponential of [[A, B], [0, 0]] h by scaling and
 *    squaring with a Taylor series), cached per instance for the last h.
 *  - NSW_KIND_STATIC: no state; y = output(t, u, p) with t the instance's current time
 *    (startTime during initialisation, t + h after fmi2DoStep(t, h)); fmi2DoStep only
 *    advances the time.
 *  - NSW_KIND_DISCRETE: a sampled system (e.g. a Kalman filter): fmi2DoStep(t, h) replaces
 *    the state by update(x, u, p, h) once, whatever h is.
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
 * evaluated on demand from the current state and the current inputs, so fmi2SetReal
 * followed by fmi2GetReal reflects direct feedthrough at once.
 *
 * fmi2DoStep refuses a currentCommunicationPoint that is not the instance's own time (to
 * NSW_TIME_RTOL, below): a master that skips or repeats a step gets fmi2Error and a message.
 *
 * No mutable globals: every piece of runtime state lives in the Instance, so many
 * instances can share one loaded library.  Every invalid call returns fmi2Error with a
 * message through the logger callback and never aborts the process.
 *
 * Memory: an instance is one allocation (the Instance record, then x, u, p, y and the
 * linear matrices, cache-line aligned), so a swarm of thousands of instances keeps a small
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

#include "fmi2Functions.h"
#include "niswarm_model.h"

#define NSW_SNAPSHOT_MAGIC 0x4e535731u /* "NSW1" */
#define NSW_SERIAL_VERSION 1
#define NSW_MAX_SUBSTEPS 100000000LL
#define NSW_TAYLOR_TERMS 30
/* fmi2DoStep accepts a currentCommunicationPoint within NSW_TIME_RTOL * max(1 s, |t|) of the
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

typedef struct {
    const NswModel *m;
    fmi2CallbackFunctions cb;
    char *name;
    fmi2Boolean logging_on;
    SimState state;
    double time;
    double start_time, stop_time;
    int stop_time_defined;
    int npar;            /* np plus one for the integration step of ODE models */
    double *x, *u, *p, *y;
    /* linear models: A, B, C, D (column major) and the exact discretisation */
    double *A, *B, *C, *D, *Ad, *Bd;
    int matrices_valid;
    int disc_valid;
    double disc_h;
    int outputs_valid;
    long long sz_arg, sz_res, sz_iw, sz_w; /* CasADi work sizes (largest over functions) */
    size_t work_cells;   /* cells of one Work */
    NswCell *own_work;   /* a Work of its own when work_cells > NSW_STACK_CELLS, else NULL */
    void *block;         /* the one allocation holding all of the above */
} Instance;

/* Scratch of one FMI call (see the top of the file): carved from `cells`. */
typedef struct {
    double *k1, *k2, *k3, *k4, *xt; /* RK4 stages and stage state (nx each) */
    double *inv;                    /* ODE invariants (n_invariants) */
    double *M, *E, *T, *S;          /* linear models: (nx+nu)^2 each (T twice) for expm */
    const double **arg;             /* CasADi work */
    double **res;
    long long int *iw;
    double *w;
} Work;

/* ------------------------------------------------------------------------- logging */

static void nsw_log(const Instance *c, fmi2Status status, const char *category,
                    const char *fmt, ...) {
    char msg[1024], escaped[2048];
    size_t i, j;
    va_list ap;
    if (c == NULL || c->cb.logger == NULL) return;
    if (status == fmi2OK && !c->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    /* The logger's message is a printf format: escape '%' so it prints verbatim. */
    for (i = 0, j = 0; msg[i] != '\0' && j + 2 < sizeof escaped; i++) {
        escaped[j++] = msg[i];
        if (msg[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name ? c->name : "?", status, category,
                 escaped);
}

static fmi2Status fail(Instance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    nsw_log(c, fmi2Error, "logStatusError", "%s", msg);
    c->state = ST_ERROR;
    return fmi2Error;
}

/* A refused call that leaves the instance usable (e.g. a query of the wrong kind). */
static fmi2Status refuse(Instance *c, const char *fmt, ...) {
    char msg[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    nsw_log(c, fmi2Error, "logStatusError", "%s", msg);
    return fmi2Error;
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
        refuse(c, "%s: not allowed after an error; call fmi2Reset or fmi2SetFMUstate", fn);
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
    if (c->cb.allocateMemory) return c->cb.allocateMemory(n, size);
    return calloc(n, size);
}

static void nsw_free(const Instance *c, void *ptr) {
    if (ptr == NULL) return;
    if (c->cb.freeMemory) c->cb.freeMemory(ptr);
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
    size_t ni = (size_t)(c->m->n_invariants > 0 ? c->m->n_invariants : 1);
    size_t n = (size_t)(c->m->kind == NSW_KIND_LINEAR ? c->m->nx + c->m->nu : 0);
    return 5 * nx + ni + 5 * n * n + (size_t)c->sz_arg + (size_t)c->sz_res +
           (size_t)c->sz_iw + (size_t)c->sz_w + 8;
}

/* Lay a Work out over `stack` (NSW_STACK_CELLS cells) or, if too small, the instance's own. */
static Work bind_work(const Instance *c, NswCell *stack) {
    NswCell *cell = c->own_work ? c->own_work : stack;
    size_t nx = (size_t)(c->m->nx > 0 ? c->m->nx : 1);
    size_t ni = (size_t)(c->m->n_invariants > 0 ? c->m->n_invariants : 1);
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

static int all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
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
static fmi2Status compute_initial_state(Instance *c, const Work *w, const char *fn) {
    if (c->m->kind == NSW_KIND_STATIC) return fmi2OK; /* no state */
    if (call1(w, &c->m->init, c->p, NULL, NULL, NULL, c->x) != 0 ||
        apply_projection(c, w) != 0)
        return fail(c, "%s: evaluating the initial state failed", fn);
    if (!all_finite(c->x, c->m->nx))
        return fail(c, "%s: the initial state computed from the parameters is not finite", fn);
    return fmi2OK;
}

static fmi2Status compute_outputs(Instance *c, const char *fn) {
    const NswModel *m = c->m;
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    int i, j;
    if (c->outputs_valid) return fmi2OK;
    w = bind_work(c, stack);
    if (c->state == ST_INITIALIZATION) {
        fmi2Status s = compute_initial_state(c, &w, fn);
        if (s != fmi2OK) return s;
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
    } else if (call1(&w, &m->output, m->kind == NSW_KIND_STATIC ? &c->time : c->x, c->u, c->p,
                     NULL, c->y) != 0) {
        return fail(c, "%s: evaluating the outputs failed", fn);
    }
    if (!all_finite(c->y, m->ny)) return fail(c, "%s: an output is not finite", fn);
    c->outputs_valid = 1;
    return fmi2OK;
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

static fmi2Status step_linear(Instance *c, const Work *w, double h) {
    const NswModel *m = c->m;
    int i, j;
    int rc = eval_matrices(c, w);
    if (rc != 0) return fail(c, "fmi2DoStep: the realisation matrices are not finite");
    if (discretise(c, w, h) != 0)
        return fail(c, "fmi2DoStep: the exact discretisation for h = %g s is not finite", h);
    for (i = 0; i < m->nx; i++) {
        double acc = 0.0;
        for (j = 0; j < m->nx; j++) acc += c->Ad[i + j * m->nx] * c->x[j];
        for (j = 0; j < m->nu; j++) acc += c->Bd[i + j * m->nx] * c->u[j];
        w->xt[i] = acc;
    }
    memcpy(c->x, w->xt, sizeof(double) * (size_t)m->nx);
    return fmi2OK;
}

/* ------------------------------------------------------------ discrete models */

static fmi2Status step_discrete(Instance *c, const Work *w, double h) {
    const NswModel *m = c->m;
    if (call1(w, &m->update, c->x, c->u, c->p, &h, w->xt) != 0)
        return fail(c, "fmi2DoStep: evaluating the update failed");
    if (!all_finite(w->xt, m->nx)) return fail(c, "fmi2DoStep: the updated state is not finite");
    memcpy(c->x, w->xt, sizeof(double) * (size_t)m->nx);
    return fmi2OK;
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
    int j;
    for (j = 0; j < m->noise_count; j++) {
        uint64_t i = 2u * (n * (uint64_t)m->noise_count + (uint64_t)j);
        double u1 = open_unit(splitmix64(key, i)), u2 = open_unit(splitmix64(key, i + 1u));
        c->x[m->noise_first + j] =
            sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2) / sqrt(h);
    }
    c->x[m->noise_counter] = (double)(n + 1u);
}

/* ------------------------------------------------------------------------- RK4 */

/* One RK4 sub-step; w->inv holds the ODE invariants of the step's inputs (if any). */
static int rk4_substep(Instance *c, const Work *w, double dt) {
    const NswModel *m = c->m;
    const double *inv = m->n_invariants > 0 ? w->inv : NULL;
    double *x = c->x, *xt = w->xt, *k1 = w->k1, *k2 = w->k2, *k3 = w->k3, *k4 = w->k4;
    int i, nx = m->nx;
    if (call1(w, &m->ode, x, c->u, c->p, inv, k1) != 0) return -1;
    for (i = 0; i < nx; i++) xt[i] = x[i] + 0.5 * dt * k1[i];
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k2) != 0) return -1;
    for (i = 0; i < nx; i++) xt[i] = x[i] + 0.5 * dt * k2[i];
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k3) != 0) return -1;
    for (i = 0; i < nx; i++) xt[i] = x[i] + dt * k3[i];
    if (call1(w, &m->ode, xt, c->u, c->p, inv, k4) != 0) return -1;
    for (i = 0; i < nx; i++)
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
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

static fmi2Status step_ode(Instance *c, const Work *w, double t0, double h) {
    const NswModel *m = c->m;
    double h_int = c->p[m->np];
    double q = h / h_int;
    long long n, k;
    if (!(q < (double)NSW_MAX_SUBSTEPS))
        return fail(c, "fmi2DoStep: h = %g s needs more than %lld sub-steps of %g s", h,
                    NSW_MAX_SUBSTEPS, h_int);
    /* n sub-steps: n - 1 of h_int and a last one of h - (n - 1) h_int in (0, h_int]. */
    n = (long long)ceil(q - 1e-9);
    if (n < 1) n = 1;
    if (m->update.eval != NULL && fabs(q - (double)n) > 1e-9 * q)
        return fail(c, "fmi2DoStep: h = %.17g s must be a whole multiple of integration_step = "
                       "%g s (this model's discrete update runs once per sub-step)", h, h_int);
    /* The inputs are held over the step: their part of the ODE once, not in every stage. */
    if (m->n_invariants > 0 &&
        call1(w, &m->ode_invariants, c->u, c->p, NULL, NULL, w->inv) != 0)
        return fail(c, "fmi2DoStep: evaluating the model failed at t = %.17g s", t0);
    for (k = 0; k < n; k++) {
        double dt = (k + 1 < n) ? h_int : h - (double)(n - 1) * h_int;
        if (rk4_substep(c, w, dt) != 0 || apply_update(c, w, dt) != 0)
            return fail(c, "fmi2DoStep: evaluating the model failed near t = %.17g s",
                        t0 + (double)k * h_int);
        if (!all_finite(c->x, m->nx))
            return fail(c, "fmi2DoStep: the state became non-finite near t = %.17g s",
                        t0 + (double)k * h_int);
    }
    return fmi2OK;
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
    fmi2CallbackFreeMemory fr = c->cb.freeMemory;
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
static Instance *new_instance(const NswModel *m, const fmi2CallbackFunctions *cb,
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
    work_size(&m->output, &sa, &sr, &si, &sw);
    work_size(&m->init, &sa, &sr, &si, &sw);
    work_size(&m->project, &sa, &sr, &si, &sw);
    work_size(&m->matrices, &sa, &sr, &si, &sw);
    work_size(&m->update, &sa, &sr, &si, &sw);
    memset(&probe, 0, sizeof probe);
    probe.m = m;
    probe.sz_arg = sa, probe.sz_res = sr, probe.sz_iw = si, probe.sz_w = sw;
    cells = work_cells(&probe);
    if (m->kind == NSW_KIND_LINEAR) doubles += 2 * nx * nx + 2 * nx * nu + ny * nx + ny * nu + 6;
    if (cells > NSW_STACK_CELLS) doubles += cells; /* NswCell is the size of a double */
    bytes = NSW_ALIGN + head + doubles * sizeof(NswCell) + len + 1;
    block = cb && cb->allocateMemory ? cb->allocateMemory(1, bytes) : calloc(1, bytes);
    if (block == NULL) return NULL;
    memset(block, 0, bytes);
    c = (Instance *)(void *)((char *)block +
                             (NSW_ALIGN - (size_t)((uintptr_t)block % NSW_ALIGN)) % NSW_ALIGN);
    *c = probe;
    c->block = block;
    if (cb) c->cb = *cb;
    c->npar = (int)npar;
    c->work_cells = cells;
    at = (double *)(void *)((char *)c + head);
    /* hot data first: what every step and every exchange touches */
    c->x = carve(&at, nx);
    c->u = carve(&at, nu);
    c->p = carve(&at, npar);
    c->y = carve(&at, ny);
    if (m->kind == NSW_KIND_LINEAR) {
        c->Ad = carve(&at, nx * nx);
        c->Bd = carve(&at, nx * nu);
        c->C = carve(&at, ny * nx);
        c->D = carve(&at, ny * nu);
        c->A = carve(&at, nx * nx);
        c->B = carve(&at, nx * nu);
    }
    if (cells > NSW_STACK_CELLS) c->own_work = (NswCell *)(void *)carve(&at, cells);
    c->name = (char *)at;
    memcpy(c->name, name, len + 1);
    return c;
}

/* ======================================================================= FMI 2.0 */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    static const char *const known[] = {"logStatusError", "logStatusWarning", "logAll"};
    Instance *c = (Instance *)comp;
    size_t i, j;
    if (c == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL)
        return refuse(c, "fmi2SetDebugLogging: categories is NULL but nCategories = %zu",
                      nCategories);
    for (i = 0; i < nCategories; i++) {
        int ok = 0;
        for (j = 0; j < sizeof known / sizeof known[0]; j++)
            if (categories[i] && strcmp(categories[i], known[j]) == 0) ok = 1;
        if (!ok)
            return refuse(c, "fmi2SetDebugLogging: unknown log category '%s'",
                          categories[i] ? categories[i] : "(null)");
    }
    c->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const NswModel *m = &nsw_model;
    Instance tmp, *c;
    (void)fmuResourceLocation;
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    if (functions) tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "?");
    if (instanceName == NULL || instanceName[0] == '\0') {
        nsw_log(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        nsw_log(&tmp, fmi2Error, "logStatusError",
                "fmi2Instantiate: %s supports Co-Simulation only", m->model_identifier);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, m->guid) != 0) {
        nsw_log(&tmp, fmi2Error, "logStatusError",
                "fmi2Instantiate: GUID '%s' does not match %s's '%s'",
                fmuGUID ? fmuGUID : "(null)", m->model_identifier, m->guid);
        return NULL;
    }
    c = new_instance(m, functions, instanceName);
    if (c == NULL) {
        nsw_log(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->logging_on = loggingOn;
    load_defaults(c);
    nsw_log(c, fmi2OK, "logAll", "fmi2Instantiate: %s instantiated", m->model_identifier);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    if (comp) free_instance((Instance *)comp);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *c = (Instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(c, "fmi2SetupExperiment", M_INST)) return fmi2Error;
    if (!isfinite(startTime))
        return fail(c, "fmi2SetupExperiment: startTime must be finite (got %g)", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return fail(c, "fmi2SetupExperiment: stopTime must be >= startTime (got %g < %g)",
                    stopTime, startTime);
    c->start_time = startTime;
    c->time = startTime;
    c->stop_time_defined = stopTimeDefined ? 1 : 0;
    c->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (!allowed(c, "fmi2EnterInitializationMode", M_INST)) return fmi2Error;
    c->state = ST_INITIALIZATION;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    fmi2Status s;
    if (!allowed(c, "fmi2ExitInitializationMode", M_INIT)) return fmi2Error;
    w = bind_work(c, stack);
    if (c->m->has_integration_step && !(c->p[c->m->np] > 0.0))
        return fail(c, "fmi2ExitInitializationMode: 'integration_step' must be > 0 (got %g)",
                    c->p[c->m->np]);
    if (c->m->kind == NSW_KIND_ODE && c->m->update.eval != NULL &&
        c->p[c->m->np] != c->m->integration_step_start)
        return fail(c, "fmi2ExitInitializationMode: 'integration_step' of %s is fixed at %g s "
                       "(the period of its discrete update; got %g)",
                    c->m->model_identifier, c->m->integration_step_start, c->p[c->m->np]);
    if (c->m->noise_count > 0 && !valid_seed(c->p[c->m->noise_seed]))
        return fail(c, "fmi2ExitInitializationMode: '%s' must be an integer in [0, 2^53) "
                       "(got %.17g)",
                    c->m->parameter_names[c->m->noise_seed], c->p[c->m->noise_seed]);
    if (c->m->kind == NSW_KIND_LINEAR) {
        int rc = eval_matrices(c, &w);
        if (rc != 0)
            return fail(c, "fmi2ExitInitializationMode: the realisation matrices are %s",
                        rc == -2 ? "not finite" : "not computable");
    }
    s = compute_initial_state(c, &w, "fmi2ExitInitializationMode");
    if (s != fmi2OK) return s;
    c->state = ST_STEP_COMPLETE;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (!allowed(c, "fmi2Terminate", M_STEP)) return fmi2Error;
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    load_defaults(c);
    return fmi2OK;
}

/* --------------------------------------------------------------- get / set Real */

static const char *vr_name(const NswModel *m, fmi2ValueReference vr) {
    unsigned nu = (unsigned)m->nu, ny = (unsigned)m->ny, np = (unsigned)m->np;
    if (vr < nu) return m->input_names[vr];
    if (vr < nu + ny) return m->output_names[vr - nu];
    if (vr < nu + ny + np) return m->parameter_names[vr - nu - ny];
    if (m->has_integration_step && vr == nu + ny + np) return "integration_step";
    return NULL;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    const NswModel *m;
    size_t i;
    if (!allowed(c, "fmi2GetReal", M_INIT | M_STEP | M_TERM | M_ERR)) return fmi2Error;
    m = c->m;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(c, "fmi2GetReal: vr or value is NULL with nvr = %zu", nvr);
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (vr_name(m, r) == NULL)
            return fail(c, "fmi2GetReal: no Real variable has value reference %u", r);
        if (r < (unsigned)m->nu) {
            value[i] = c->u[r];
        } else if (r < (unsigned)(m->nu + m->ny)) {
            fmi2Status s = compute_outputs(c, "fmi2GetReal");
            if (s != fmi2OK) return s;
            value[i] = c->y[r - m->nu];
        } else {
            value[i] = c->p[r - m->nu - m->ny];
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    const NswModel *m;
    size_t i;
    if (!allowed(c, "fmi2SetReal", M_INST | M_INIT | M_STEP)) return fmi2Error;
    m = c->m;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(c, "fmi2SetReal: vr or value is NULL with nvr = %zu", nvr);
    /* Check every value first: a refused call changes nothing. */
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        const char *name = vr_name(m, r);
        if (name == NULL)
            return fail(c, "fmi2SetReal: no Real variable has value reference %u", r);
        if (r >= (unsigned)m->nu && r < (unsigned)(m->nu + m->ny))
            return fail(c, "fmi2SetReal: '%s' is an output and cannot be set", name);
        if (r >= (unsigned)(m->nu + m->ny) && c->state == ST_STEP_COMPLETE)
            return fail(c, "fmi2SetReal: '%s' is a fixed parameter, settable only before "
                           "fmi2ExitInitializationMode",
                        name);
        if (!isfinite(value[i]))
            return fail(c, "fmi2SetReal: '%s' must be finite (got %g)", name, value[i]);
        if (m->has_integration_step && r == (unsigned)(m->nu + m->ny + m->np) &&
            !(value[i] > 0.0))
            return fail(c, "fmi2SetReal: 'integration_step' must be > 0 (got %g)", value[i]);
    }
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r < (unsigned)m->nu) {
            c->u[r] = value[i];
        } else {
            c->p[r - m->nu - m->ny] = value[i];
            c->matrices_valid = 0;
        }
    }
    if (nvr > 0) c->outputs_valid = 0;
    return fmi2OK;
}

/* ------------------------------------------------- Integer / Boolean / String */

#define NO_VARIABLES(fn, kind)                                                               \
    Instance *c = (Instance *)comp;                                                          \
    (void)value;                                                                             \
    if (c == NULL) return fmi2Error;                                                         \
    if (nvr == 0) return fmi2OK;                                                             \
    return fail(c, fn ": %s has no " kind " variables (value reference %u)",                 \
                c->m->model_identifier, vr ? vr[0] : 0u)

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    NO_VARIABLES("fmi2GetInteger", "Integer");
}
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    NO_VARIABLES("fmi2SetInteger", "Integer");
}
fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    NO_VARIABLES("fmi2GetBoolean", "Boolean");
}
fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    NO_VARIABLES("fmi2SetBoolean", "Boolean");
}
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    NO_VARIABLES("fmi2GetString", "String");
}
fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    NO_VARIABLES("fmi2SetString", "String");
}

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

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    Instance *c = (Instance *)comp;
    Snapshot *s;
    if (!allowed(c, "fmi2GetFMUstate", M_INST | M_INIT | M_STEP | M_TERM)) return fmi2Error;
    if (FMUstate == NULL) return fail(c, "fmi2GetFMUstate: FMUstate is NULL");
    s = (Snapshot *)*FMUstate;
    if (s != NULL && !valid_snapshot(c, s))
        return fail(c, "fmi2GetFMUstate: *FMUstate is not a state of this FMU");
    if (s == NULL) s = new_snapshot(c);
    if (s == NULL) return fail(c, "fmi2GetFMUstate: out of memory");
    s->state = c->state;
    s->time = c->time;
    memcpy(s->x, c->x, sizeof(double) * (size_t)c->m->nx);
    memcpy(s->u, c->u, sizeof(double) * (size_t)c->m->nu);
    memcpy(s->p, c->p, sizeof(double) * (size_t)c->npar);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    Instance *c = (Instance *)comp;
    const Snapshot *s = (const Snapshot *)FMUstate;
    if (!allowed(c, "fmi2SetFMUstate", M_INST | M_INIT | M_STEP | M_TERM | M_ERR))
        return fmi2Error;
    if (!valid_snapshot(c, s)) return fail(c, "fmi2SetFMUstate: not a state of this FMU");
    c->state = s->state;
    c->time = s->time;
    memcpy(c->x, s->x, sizeof(double) * (size_t)c->m->nx);
    memcpy(c->u, s->u, sizeof(double) * (size_t)c->m->nu);
    memcpy(c->p, s->p, sizeof(double) * (size_t)c->npar);
    c->matrices_valid = 0;
    c->disc_valid = 0;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    if (!valid_snapshot(c, (Snapshot *)*FMUstate))
        return fail(c, "fmi2FreeFMUstate: not a state of this FMU");
    delete_snapshot(c, (Snapshot *)*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized layout: int32 magic, version, nx, nu, npar, state; then doubles time, x, u, p. */
static size_t serial_size(const Instance *c) {
    return 6 * sizeof(int32_t) +
           sizeof(double) * (size_t)(1 + c->m->nx + c->m->nu + c->npar);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate,
                                      size_t *size) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (size == NULL || !valid_snapshot(c, (Snapshot *)FMUstate))
        return refuse(c, "fmi2SerializedFMUstateSize: invalid FMU state or size pointer");
    *size = serial_size(c);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    Instance *c = (Instance *)comp;
    const Snapshot *s = (const Snapshot *)FMUstate;
    int32_t head[6];
    char *out = (char *)serializedState;
    if (c == NULL) return fmi2Error;
    if (!valid_snapshot(c, s) || serializedState == NULL)
        return refuse(c, "fmi2SerializeFMUstate: invalid FMU state or buffer");
    if (size < serial_size(c))
        return refuse(c, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size,
                      serial_size(c));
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
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    Instance *c = (Instance *)comp;
    const char *in = (const char *)serializedState;
    int32_t head[6];
    Snapshot *s;
    if (c == NULL) return fmi2Error;
    if (serializedState == NULL || FMUstate == NULL)
        return refuse(c, "fmi2DeSerializeFMUstate: NULL buffer or FMUstate pointer");
    if (size != serial_size(c))
        return refuse(c, "fmi2DeSerializeFMUstate: %zu bytes given, %zu expected", size,
                      serial_size(c));
    memcpy(head, in, sizeof head);
    if (head[0] != (int32_t)NSW_SNAPSHOT_MAGIC || head[1] != NSW_SERIAL_VERSION ||
        head[2] != c->m->nx || head[3] != c->m->nu || head[4] != c->npar ||
        head[5] < ST_INSTANTIATED || head[5] > ST_TERMINATED)
        return refuse(c, "fmi2DeSerializeFMUstate: not a serialized state of %s",
                      c->m->model_identifier);
    s = new_snapshot(c);
    if (s == NULL) return refuse(c, "fmi2DeSerializeFMUstate: out of memory");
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
        return refuse(c, "fmi2DeSerializeFMUstate: the serialized state holds non-finite values");
    }
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    Instance *c = (Instance *)comp;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    if (c == NULL) return fmi2Error;
    return refuse(c, "fmi2GetDirectionalDerivative: not provided by %s "
                     "(providesDirectionalDerivative=\"false\")",
                  c->m->model_identifier);
}

/* ------------------------------------------------------------- Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    (void)vr; (void)order; (void)value;
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2SetRealInputDerivatives: %s holds inputs constant over a step "
                     "(canInterpolateInputs=\"false\")",
                  c->m->model_identifier);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    (void)vr; (void)order; (void)value;
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return refuse(c, "fmi2GetRealOutputDerivatives: not provided by %s "
                     "(maxOutputDerivativeOrder=\"0\")",
                  c->m->model_identifier);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *c = (Instance *)comp;
    double t0 = currentCommunicationPoint, h = communicationStepSize;
    NswCell stack[NSW_STACK_CELLS];
    Work w;
    fmi2Status s;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(c, "fmi2DoStep", M_STEP)) return fmi2Error;
    if (!isfinite(t0)) return fail(c, "fmi2DoStep: currentCommunicationPoint is not finite");
    if (!(h > 0.0) || !isfinite(h))
        return fail(c, "fmi2DoStep: communicationStepSize must be > 0 and finite (got %g)", h);
    if (fabs(t0 - c->time) > NSW_TIME_RTOL * fmax(1.0, fabs(c->time)))
        return fail(c, "fmi2DoStep: currentCommunicationPoint = %.17g s but the instance is at "
                       "t = %.17g s (a %s of %.3g s; tolerance %.3g s)",
                    t0, c->time, t0 > c->time ? "jump forward" : "step back",
                    fabs(t0 - c->time), NSW_TIME_RTOL * fmax(1.0, fabs(c->time)));
    if (c->stop_time_defined && t0 + h > c->stop_time * (1.0 + 1e-12) + 1e-12)
        return fail(c, "fmi2DoStep: t + h = %.17g s is beyond stopTime = %.17g s", t0 + h,
                    c->stop_time);
    w = bind_work(c, stack);
    if (c->m->kind == NSW_KIND_LINEAR) s = step_linear(c, &w, h);
    else if (c->m->kind == NSW_KIND_STATIC) s = fmi2OK; /* nothing to integrate */
    else if (c->m->kind == NSW_KIND_DISCRETE) s = step_discrete(c, &w, h);
    else s = step_ode(c, &w, t0, h);
    if (s != fmi2OK) return s;
    if (c->m->noise_count > 0) draw_noise(c, h);
    c->time = t0 + h;
    c->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    return refuse(c, "fmi2CancelStep: %s steps synchronously; nothing to cancel",
                  c->m->model_identifier);
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    Instance *c = (Instance *)comp;
    (void)s; (void)value;
    if (c == NULL) return fmi2Error;
    return refuse(c, "fmi2GetStatus: %s steps synchronously (no pending status)",
                  c->m->model_identifier);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = c->time;
        return fmi2OK;
    }
    return refuse(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Integer *value) {
    Instance *c = (Instance *)comp;
    (void)s; (void)value;
    if (c == NULL) return fmi2Error;
    return refuse(c, "fmi2GetIntegerStatus: no integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    Instance *c = (Instance *)comp;
    if (c == NULL) return fmi2Error;
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return refuse(c, "fmi2GetBooleanStatus: only fmi2Terminated is available");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    Instance *c = (Instance *)comp;
    (void)s; (void)value;
    if (c == NULL) return fmi2Error;
    return refuse(c, "fmi2GetStringStatus: no string status is defined");
}
