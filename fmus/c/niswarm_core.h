/* niswarm_core.h: the model-independent core that both FMI wrappers call (hand-written).
 *
 * niswarm_core.c holds everything an FMU instance does: its memory, the state machine,
 * get/set of the Float64 variables, the step (RK4, exact ZOH, discrete update, seeded noise),
 * FMU-state snapshots and their serialisation.  niswarm_fmi2.c and niswarm_fmi3.c are thin
 * translations of one standard's entry points onto these calls, so an FMI 2.0 FMU and an
 * FMI 3.0 FMU of the same model run the same C code and give bit-identical results.
 *
 * Statuses: NswStatus has the numeric values of fmi2Status and fmi3Status (OK 0 ... Fatal 4).
 * Every function taking `fn` names the calling entry point in its messages.
 * Every function here is hidden (NSW_HIDDEN): two FMUs loaded into one process with
 * RTLD_GLOBAL cannot interpose each other's core.
 */
#ifndef NISWARM_CORE_H
#define NISWARM_CORE_H

#include <stddef.h>

#include "niswarm_model.h"

typedef enum {
    NSW_OK = 0,
    NSW_WARNING = 1,
    NSW_DISCARD = 2,
    NSW_ERROR = 3,
    NSW_FATAL = 4
} NswStatus;

typedef struct NswHost NswHost;

/* Deliver one finished message (not a format string) to the host's logger. */
typedef void (*nsw_log_fn)(const NswHost *host, const char *instance_name, NswStatus status,
                           const char *category, const char *message);

/* What the wrapper of one standard tells the core about its host (the importer). */
struct NswHost {
    void *env;                            /* the importer's environment, passed back */
    void (*logger)(void);                 /* the standard's logger (cast back by `log`) */
    nsw_log_fn log;                       /* NULL: no messages */
    void *(*alloc)(size_t n, size_t size); /* NULL: calloc */
    void (*release)(void *ptr);           /* NULL: free */
    const char *recover_hint;             /* e.g. "call fmi2Reset or fmi2SetFMUstate" */
    const char *exit_init_name;           /* e.g. "fmi2ExitInitializationMode" */
    const char *real_type;                /* "Real" (FMI 2) or "Float64" (FMI 3) */
    int time_vr;                          /* >= 0: the value reference of the read-only
                                             independent variable `time` (FMI 3); -1: none */
};

typedef struct NswInstance NswInstance;

/* Messages before an instance exists (instantiation errors). */
NSW_HIDDEN void nsw_host_error(const NswHost *host, const char *instance_name, const char *fmt,
                               ...);
/* The instance of nsw_model named `name` (host copied), or NULL when out of memory. */
NSW_HIDDEN NswInstance *nsw_instantiate(const NswHost *host, const char *name, int logging_on);
NSW_HIDDEN void nsw_free_instance(NswInstance *c);
NSW_HIDDEN const NswModel *nsw_model_of(const NswInstance *c);
/* A refused call that leaves the instance usable; always NSW_ERROR. */
NSW_HIDDEN NswStatus nsw_refuse(NswInstance *c, const char *fmt, ...);
NSW_HIDDEN void nsw_info(const NswInstance *c, const char *fmt, ...);

NSW_HIDDEN NswStatus nsw_set_debug_logging(NswInstance *c, const char *fn, int logging_on,
                                           size_t n_categories, const char *const categories[]);
NSW_HIDDEN NswStatus nsw_setup_experiment(NswInstance *c, const char *fn, double start_time,
                                          int stop_time_defined, double stop_time);
NSW_HIDDEN NswStatus nsw_enter_initialization(NswInstance *c, const char *fn);
NSW_HIDDEN NswStatus nsw_exit_initialization(NswInstance *c, const char *fn);
NSW_HIDDEN NswStatus nsw_terminate(NswInstance *c, const char *fn);
NSW_HIDDEN void nsw_reset(NswInstance *c);

NSW_HIDDEN NswStatus nsw_get_real(NswInstance *c, const char *fn, const unsigned int vr[],
                                  size_t nvr, double value[]);
NSW_HIDDEN NswStatus nsw_set_real(NswInstance *c, const char *fn, const unsigned int vr[],
                                  size_t nvr, const double value[]);
/* nvr == 0 is OK; any other is refused: the model has no variables of `kind`. */
NSW_HIDDEN NswStatus nsw_no_variables(NswInstance *c, const char *fn, const char *kind,
                                      const unsigned int vr[], size_t nvr);

NSW_HIDDEN NswStatus nsw_do_step(NswInstance *c, const char *fn, double t0, double h);
NSW_HIDDEN double nsw_time(const NswInstance *c);

NSW_HIDDEN NswStatus nsw_get_state(NswInstance *c, const char *fn, void **state);
NSW_HIDDEN NswStatus nsw_set_state(NswInstance *c, const char *fn, const void *state);
NSW_HIDDEN NswStatus nsw_free_state(NswInstance *c, const char *fn, void **state);
NSW_HIDDEN NswStatus nsw_serialized_size(NswInstance *c, const char *fn, const void *state,
                                         size_t *size);
NSW_HIDDEN NswStatus nsw_serialize(NswInstance *c, const char *fn, const void *state,
                                   unsigned char *out, size_t size);
NSW_HIDDEN NswStatus nsw_deserialize(NswInstance *c, const char *fn, const unsigned char *in,
                                     size_t size, void **state);

#endif /* NISWARM_CORE_H */
