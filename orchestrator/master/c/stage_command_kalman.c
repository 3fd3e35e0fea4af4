/* The CommandKalmanFilter stage (stages/_command_kalman.py), per agent and axis with the
 * command u applied over the last step (p->applied) and the fix z = v:
 *     p_pred = f00 p + f01 v + g0 u,  v_pred = f11 v + g1 u,  e = z - p_pred,
 *     p = p_pred + k0 e,  v = v_pred + k1 e,
 * each a sequence of IEEE operations in numpy's order (left to right, no FMA); the first
 * point sets p = z, v = 0.  An agent already updated at point k keeps its estimate (a point
 * handed back to the Python path is not filtered twice).  State shared with Python. */
#include "niswarm_stage.h"

typedef struct {
    double f00, f01, f11, g0, g1, k0, k1;
    double *p, *v; /* (m, 3) the estimates after the last update */
    long *stamp;   /* (m) the point of that update (-1: none) */
} nsw_command_kalman_state;

int nsw_stage_command_kalman(void *state, const nsw_point *pt, double z[3])
{
    const nsw_command_kalman_state *s = state;
    const size_t i = pt->i;
    double *p = s->p + 3 * i, *v = s->v + 3 * i;
    if (s->stamp[i] != pt->k) {
        if (s->stamp[i] < 0) {
            for (int d = 0; d < 3; ++d) {
                p[d] = z[d];
                v[d] = 0.0;
            }
        } else {
            const double *u = pt->applied;
            for (int d = 0; d < 3; ++d) {
                const double p_pred = s->f00 * p[d] + s->f01 * v[d] + s->g0 * u[d];
                const double v_pred = s->f11 * v[d] + s->g1 * u[d];
                const double e = z[d] - p_pred;
                p[d] = p_pred + s->k0 * e;
                v[d] = v_pred + s->k1 * e;
            }
        }
        s->stamp[i] = pt->k;
    }
    z[0] = p[0]; z[1] = p[1]; z[2] = p[2];
    return 0;
}
