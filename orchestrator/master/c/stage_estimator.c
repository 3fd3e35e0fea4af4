/* The OnboardEstimator stage (stages/_onboard.py): the hand-over between agent i's plant,
 * the measurement chain and agent i's estimator FMU instance (a slave stepped with the
 * others).  At point k: read the plant's IMU and attitude (one fmi2GetReal of 7 values),
 * write the estimator's 11 inputs (those 7, the measurement so far v, fix.valid =
 * k % fix_every == 0) with one fmi2SetReal, read its pos.* and fix.accepted with one
 * fmi2GetReal; v becomes pos.*.  The same calls on each instance, in the same order, as
 * OnboardEstimator.measure, which reads the IMU through the execution's batched read.
 *
 * fixes[i] and accepted[i] count the fixes given to agent i's estimator and those it
 * accepted (fix.accepted > 0.5), as the Python stage counts them (in the same arrays);
 * last_k[i] and last_flag[i] keep the latest point counted and its acceptance, for the
 * stage to undo the counts of points the reference path does not reach after a failure. */
#include <stdint.h>

#include "niswarm_stage.h"

typedef int (*nsw_real_fn)(void *, const unsigned int *, size_t, double *);

typedef struct {
    void *const *fns;
    void *const *comps;
    const unsigned int *const *vrs;
} nsw_ports;

typedef struct {
    nsw_ports sensors;   /* the plants' imu.acc.x..z, q.w..z (fmi2GetReal) */
    nsw_ports inputs;    /* the estimators' 11 inputs (fmi2SetReal) */
    nsw_ports outputs;   /* the estimators' pos.x..z, fix.accepted (fmi2GetReal) */
    long fix_every;      /* >= 1 */
    int64_t *fixes;      /* (m) */
    int64_t *accepted;   /* (m) */
    int64_t *last_k;     /* (m) the latest point counted (-1: none) */
    int64_t *last_flag;  /* (m) its acceptance (0 or 1) */
    int32_t *failed;     /* (m) which call failed: 1 sensors, 2 inputs, 3 outputs */
} nsw_estimator_state;

int nsw_stage_estimator(void *state, const nsw_point *p, double v[3])
{
    const nsw_estimator_state *s = state;
    const size_t i = p->i;
    double in[11], out[4];
    int st = ((nsw_real_fn)s->sensors.fns[i])(s->sensors.comps[i], s->sensors.vrs[i], 7, in);
    if (st > 1) {
        s->failed[i] = 1;
        return st;
    }
    in[7] = v[0];
    in[8] = v[1];
    in[9] = v[2];
    const int valid = p->k % s->fix_every == 0;
    in[10] = valid ? 1.0 : 0.0;
    st = ((nsw_real_fn)s->inputs.fns[i])(s->inputs.comps[i], s->inputs.vrs[i], 11, in);
    if (st > 1) {
        s->failed[i] = 2;
        return st;
    }
    st = ((nsw_real_fn)s->outputs.fns[i])(s->outputs.comps[i], s->outputs.vrs[i], 4, out);
    if (st > 1) {
        s->failed[i] = 3;
        return st;
    }
    v[0] = out[0];
    v[1] = out[1];
    v[2] = out[2];
    const int64_t flag = out[3] > 0.5;
    s->fixes[i] += valid;
    s->accepted[i] += flag;
    s->last_flag[i] = flag;
    s->last_k[i] = p->k;
    return 0;
}
