/* The PositionOutliers stage (stages/_position.py): where this point's pre-drawn hit mask
 * is set, v += its displacement row, one IEEE addition per axis, as numpy's
 * out[hit] += rows[hit] (the draws, the normalisation and the count stay in Python). */
#include "niswarm_stage.h"

typedef struct {
    const unsigned char *hit; /* (count, m): this call's points, nonzero where an outlier */
    const double *rows;       /* (count, m, 3): distance * direction [m] */
} nsw_outlier_state;

int nsw_stage_outliers(void *state, const nsw_point *p, double v[3])
{
    const nsw_outlier_state *s = state;
    const size_t r = (size_t)p->j * p->m + p->i;
    if (!s->hit[r]) return 0;
    const double *d = s->rows + 3 * r;
    v[0] = v[0] + d[0];
    v[1] = v[1] + d[1];
    v[2] = v[2] + d[2];
    return 0;
}
