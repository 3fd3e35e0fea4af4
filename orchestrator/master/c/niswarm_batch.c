/* niswarm: one call from Python runs one FMI function on many FMU instances.
 *
 * The co-simulation master makes the same call (fmi2SetReal, fmi2GetReal, fmi2DoStep) on
 * every instance at every communication point.  From Python each call costs a few
 * microseconds of ctypes overhead, about as much as an RK4 doStep itself; these loops make
 * it one ctypes call per phase.  The function pointers are the instances' own (each FMU's
 * library), so this is exactly the sequence of FMI calls the Python loop would make.
 *
 * Both loops stop at the first instance whose status is above fmi2Warning and return its
 * index (or -1 when all succeeded); statuses[i] holds each status for the caller to check.
 */
#include <stddef.h>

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
