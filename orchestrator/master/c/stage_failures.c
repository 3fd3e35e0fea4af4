/* The AgentFailures stage (stages/_failures.py), on COMMAND: from each failure's point
 * k_fail on, agent i's command v is replaced: motor-stop -> 0; land -> the landing law
 *     vel = (y - y_prev) / h,  w = kp (p_land - y),  |w| = sqrt((w0 w0 + w1 w1) + w2 w2),
 *     w = w (v_max / |w|) when |w| > v_max,  v = kv (w - vel),
 * with p_land = (y0, y1, 0) at k_fail and y = p->out the agent's true position, the same
 * IEEE operations as AgentFailures.replace.  prev / started / target are shared with it.
 * The timed actions (unguard, motors off, the graph) run in Python between C calls. */
#include <math.h>

#include "niswarm_stage.h"

typedef struct {
    size_t n;                   /* failures, in the scenario's order */
    const long *agent;          /* (n) each one's agent */
    const long *land;           /* (n) 1: land, 0: motor-stop */
    const long *k_fail;         /* (n) */
    const double *speed;        /* (n) landing speed v_max [m/s] */
    double h, kp, kv;
    int lands;                  /* some failure lands: keep y_prev */
    double *target;             /* (m, 3) p_land */
    double *prev;               /* (m, 3) the true positions of the last point */
    unsigned char *started;     /* (m) prev holds a point already */
} nsw_failures_state;

int nsw_stage_failures(void *state, const nsw_point *p, double v[3])
{
    const nsw_failures_state *s = state;
    const size_t i = p->i;
    const double *y = p->out;
    double *prev = s->prev + 3 * i, *target = s->target + 3 * i;
    if (!s->started[i]) {
        prev[0] = y[0]; prev[1] = y[1]; prev[2] = y[2];
        s->started[i] = 1;
    }
    for (size_t e = 0; e < s->n; ++e) {
        if ((size_t)s->agent[e] != i || p->k < s->k_fail[e]) continue;
        if (!s->land[e]) {
            v[0] = 0.0; v[1] = 0.0; v[2] = 0.0;
            continue;
        }
        if (p->k == s->k_fail[e]) {
            target[0] = y[0]; target[1] = y[1]; target[2] = 0.0;
        }
        double vel[3], w[3];
        for (int d = 0; d < 3; ++d) {
            vel[d] = (y[d] - prev[d]) / s->h;
            w[d] = s->kp * (target[d] - y[d]);
        }
        const double speed = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
        if (speed > s->speed[e]) {
            const double scale = s->speed[e] / speed;
            for (int d = 0; d < 3; ++d) w[d] = w[d] * scale;
        }
        for (int d = 0; d < 3; ++d) v[d] = s->kv * (w[d] - vel[d]);
    }
    if (s->lands) {
        prev[0] = y[0]; prev[1] = y[1]; prev[2] = y[2];
    }
    return 0;
}
