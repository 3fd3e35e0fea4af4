/* The PositionNoise stage (stages/_noise.py): v += this point's pre-drawn noise row,
 * one IEEE addition per axis, as numpy's np.add(measured, draws). */
#include "niswarm_stage.h"

typedef struct {
    const double *rows; /* (count, m, 3): the noise of this call's points */
} nsw_noise_state;

int nsw_stage_noise(void *state, const nsw_point *p, double v[3])
{
    const nsw_noise_state *s = state;
    const double *z = s->rows + ((size_t)p->j * p->m + p->i) * 3;
    v[0] = v[0] + z[0];
    v[1] = v[1] + z[1];
    v[2] = v[2] + z[2];
    return 0;
}
