/* The crazyflie-ekf stages (stages/_cf_ekf.py).
 *
 * nsw_stage_cf_ekf (MEASURED): the hand-over between agent i's plant and its cf_ekf
 * estimator instance.  At point k: read the plant's imu_mean.acc.x..z, imu_mean.gyro.x..z (one
 * fmi2GetReal of 6 values), write them to the estimator (one fmi2SetReal), read its
 * pos.*, vel.*, q.*, nis, nis.dof, rejected (one fmi2GetReal of 13); v becomes pos.*, the
 * 10 estimate values go to estimate[i], the last 3 are added to sums[i] (the sums before
 * in last_before[i], the point in last_k[i], for the stage to undo a point the reference path
 * does not reach after a failure) — the same calls and sums as CrazyflieEkfHandover.measure.
 * The same GetReal reads the plant's true pos.*, vel.*, q.* after the IMU (16 values); the
 * error at point k (0 <= k < points) goes to errors[i, k] (estimate - truth for pos, vel;
 * conj(q_true) * q_est), recorded[i, k] = 1: the operations of EstimateBuffer.record.
 *
 * nsw_stage_fly_on_estimate (PLANT_INPUTS): writes estimate[i] (this point's) to the plant's
 * est.* inputs, as FlyOnEstimate.plant_inputs. */
#include <stdint.h>

#include "niswarm_stage.h"

typedef int (*nsw_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*nsw_set_fn)(void *, const unsigned int *, size_t, const double *);

typedef struct {
    void *const *fns;
    void *const *comps;
    const unsigned int *const *vrs;
} nsw_ekf_ports;

typedef struct {
    nsw_ekf_ports sensors;  /* the plants' imu_mean.acc.*, imu_mean.gyro.* (fmi2GetReal) */
    nsw_ekf_ports inputs;   /* the estimators' imu.acc.*, imu.gyro.* (fmi2SetReal) */
    nsw_ekf_ports outputs;  /* the estimators' 13 outputs (fmi2GetReal) */
    double *estimate;       /* (m, 10) */
    double *sums;           /* (m, 3) nis, dof, rejected */
    int64_t *last_k;        /* (m) the latest point summed (-1: none) */
    double *last_before;    /* (m, 3) the sums before it */
    int32_t *failed;        /* (m) which call failed: 1 sensors, 2 inputs, 3 outputs */
    double *errors;         /* (m, points, 10) the estimation error per point */
    int8_t *recorded;       /* (m, points) 1: errors[i, k] holds point k */
    int64_t points;
} nsw_cf_ekf_state;

static void record_error(const nsw_cf_ekf_state *s, size_t i, int64_t k, const double *est,
                         const double *tru)
{
    if (k < 0 || k >= s->points)
        return;
    double *e = s->errors + ((size_t)i * (size_t)s->points + (size_t)k) * 10;
    for (int c = 0; c < 6; ++c)
        e[c] = est[c] - tru[c];
    const double tw = tru[6], tx = tru[7], ty = tru[8], tz = tru[9];
    const double ew = est[6], ex = est[7], ey = est[8], ez = est[9];
    e[6] = tw * ew + tx * ex + ty * ey + tz * ez;
    e[7] = tw * ex - ew * tx - ty * ez + tz * ey;
    e[8] = tw * ey - ew * ty - tz * ex + tx * ez;
    e[9] = tw * ez - ew * tz - tx * ey + ty * ex;
    s->recorded[(size_t)i * (size_t)s->points + (size_t)k] = 1;
}

int nsw_stage_cf_ekf(void *state, const nsw_point *p, double v[3])
{
    const nsw_cf_ekf_state *s = state;
    const size_t i = p->i;
    double imu[16], out[13];  /* imu: the 6 IMU values, then the true pos, vel, q */
    int st = ((nsw_real_fn)s->sensors.fns[i])(s->sensors.comps[i], s->sensors.vrs[i], 16, imu);
    if (st > 1) {
        s->failed[i] = 1;
        return st;
    }
    st = ((nsw_real_fn)s->inputs.fns[i])(s->inputs.comps[i], s->inputs.vrs[i], 6, imu);
    if (st > 1) {
        s->failed[i] = 2;
        return st;
    }
    st = ((nsw_real_fn)s->outputs.fns[i])(s->outputs.comps[i], s->outputs.vrs[i], 13, out);
    if (st > 1) {
        s->failed[i] = 3;
        return st;
    }
    for (int c = 0; c < 10; ++c)
        s->estimate[i * 10 + c] = out[c];
    for (int c = 0; c < 3; ++c) {
        s->last_before[i * 3 + c] = s->sums[i * 3 + c];
        s->sums[i * 3 + c] += out[10 + c];
    }
    s->last_k[i] = p->k;
    record_error(s, i, p->k, out, imu + 6);
    v[0] = out[0];
    v[1] = out[1];
    v[2] = out[2];
    return 0;
}

typedef struct {
    void *const *fns;                /* (m) each plant's fmi2SetReal */
    void *const *comps;              /* (m) its component */
    const unsigned int *const *vrs;  /* (m) the value references of est.* */
    size_t size;                     /* values per agent (10) */
    const double *estimate;          /* (m, 10) */
} nsw_fly_state;

int nsw_stage_fly_on_estimate(void *state, const nsw_point *p, double v[3])
{
    (void)v;
    const nsw_fly_state *s = state;
    const size_t i = p->i;
    const int st = ((nsw_set_fn)s->fns[i])(s->comps[i], s->vrs[i], s->size,
                                           s->estimate + i * s->size);
    return st > 1 ? st : 0;
}
