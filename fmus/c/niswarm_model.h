/* niswarm_model.h: the table a generated model file hands to the generic FMI 2.0 CS wrapper.
 *
 * The wrapper (niswarm_fmi2.c) is model independent: everything it knows about a model
 * (sizes, names, start values, CasADi-generated functions) comes from the one constant
 * `nsw_model` that the generated <model>_model.c defines.  The table is read-only, so
 * many instances can share one loaded shared library.
 *
 * Value references are positions: inputs [0, nu), outputs [nu, nu+ny), parameters
 * [nu+ny, nu+ny+np) and, for ODE models, the integration step at vr = nu+ny+np.
 */
#ifndef NISWARM_MODEL_H
#define NISWARM_MODEL_H

/* Signatures of CasADi CodeGenerator output (casadi_real = double,
 * casadi_int = long long int, no memory objects). */
typedef int (*nsw_eval_fn)(const double **arg, double **res, long long int *iw, double *w,
                           int mem);
typedef int (*nsw_work_fn)(long long int *sz_arg, long long int *sz_res, long long int *sz_iw,
                           long long int *sz_w);

typedef struct {
    nsw_eval_fn eval; /* NULL when the model has no such function */
    nsw_work_fn work;
} NswFunction;

typedef enum {
    NSW_KIND_ODE = 0,   /* x' = ode(x,u,p), y = output(x,u,p); fixed-step RK4 */
    NSW_KIND_LINEAR = 1, /* x' = A x + B u, y = C x + D u with (A,B,C,D) = matrices(p); exact ZOH */
    NSW_KIND_STATIC = 2, /* no state (nx = 0): y = output(t, u, p) at the current time */
    NSW_KIND_DISCRETE = 3 /* x <- update(x, u, p, h) once per fmi2DoStep; y = output(x,u,p) */
} NswKind;

typedef struct {
    const char *model_identifier;
    const char *guid;
    NswKind kind;
    int nx, nu, ny, np;               /* np: model parameters, without the integration step */
    int has_integration_step;         /* 1: parameter vr nu+ny+np is the RK4 sub-step [s] */
    double integration_step_start;    /* its start value [s] */
    const char *const *input_names;   /* nu names */
    const char *const *output_names;  /* ny names */
    const char *const *parameter_names; /* np names */
    const double *input_start;        /* nu values */
    const double *parameter_start;    /* np values */
    NswFunction ode;      /* (x, u, p[, c]) -> xdot   (ODE kind) */
    NswFunction output;   /* (x, u, p) -> y (ODE kind); (t, u, p) -> y (STATIC kind) */
    NswFunction init;     /* (p) -> x0                (ODE and LINEAR kinds) */
    NswFunction project;  /* (x) -> x after each RK4 sub-step, optional */
    NswFunction matrices; /* (p) -> (A, B, C, D) dense, column major (LINEAR kind) */
    NswFunction update;   /* (x, u, p, h) -> x at the end of the step (DISCRETE kind); for the
                           * ODE kind, optional: after every sub-step of h (a discrete tick) */
    /* Seeded noise (ODE kind; -1 / 0 when none): after every fmi2DoStep(t, h) the wrapper
     * writes noise_count independent N(0, 1/h) draws (the mean over the step of white noise
     * of unit intensity) into the states [noise_first, noise_first + noise_count), draw j of
     * step n being SplitMix64 at counter 2 (n noise_count + j) (+1) of the seed parameter
     * noise_seed, by Box-Muller; n is the state noise_counter (steps drawn so far), so the
     * noise is a function of (seed, step) and FMU-state snapshots carry it.  The model keeps
     * those states constant (zero derivative). */
    int noise_first, noise_count, noise_counter, noise_seed;
    /* (u, p) -> c: the parts of ode free of x, once per fmi2DoStep (inputs are held); ode
     * then takes c as a fourth input.  NULL (and n_invariants 0): ode is (x, u, p). */
    NswFunction ode_invariants;
    int n_invariants;
    /* (x, u, p) -> c (DISCRETE kind): the part of output and update free of h (a filter's
     * measurement correction), evaluated once per step: with the outputs (and kept with
     * them) or, when they were not read, by fmi2DoStep; output is then (x, u, p, c) -> y
     * and update (x, u, p, h, c) -> x.  NULL (and n_correct 0): output and update as above. */
    NswFunction correct;
    int n_correct;
    /* (x, u, p, c) -> d (ODE kind with an update): the parts of ode that depend on the
     * states of zero derivative (held over a sub-step: only the update moves them), the
     * inputs, the parameters and c only, once per sub-step (before its RK4 stages); ode then
     * takes [c; d] as its fourth input.  NULL (and n_held 0): none. */
    NswFunction ode_held;
    int n_held;
    /* ODE kind: the states [nx_moving, nx) have the constant derivative 0 (ode writes +0.0
     * there), so RK4 makes each of them x + 0.0 in every stage and at the combination: the
     * core does that once per sub-step instead of in its stage loops. */
    int nx_moving;
} NswModel;

/* Hidden even when built without -fvisibility=hidden (e.g. by `fmpy compile`), so two
 * FMUs loaded with RTLD_GLOBAL cannot interpose each other's tables. */
#if defined(__GNUC__) && !defined(_WIN32)
#define NSW_HIDDEN __attribute__((visibility("hidden")))
#else
#define NSW_HIDDEN
#endif

extern NSW_HIDDEN const NswModel nsw_model;

#endif /* NISWARM_MODEL_H */
