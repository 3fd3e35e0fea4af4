/* The PositionDelay stage (stages/_delay.py): v goes into slot k mod (S+1) of the ring
 * and v becomes slot (k-S) mod (S+1) (slot 0, point 0's input, while k < S). */
#include "niswarm_stage.h"

typedef struct {
    long steps;   /* S >= 1 */
    double *ring; /* (S+1, m, 3), shared with the Python stage */
} nsw_delay_state;

int nsw_stage_delay(void *state, const nsw_point *p, double v[3])
{
    const nsw_delay_state *s = state;
    const size_t slots = (size_t)s->steps + 1, m = p->m, i = p->i;
    double *in = s->ring + ((size_t)p->k % slots * m + i) * 3;
    const double *out = s->ring + ((p->k >= s->steps ? (size_t)(p->k - s->steps) % slots : 0) * m + i) * 3;
    in[0] = v[0]; in[1] = v[1]; in[2] = v[2];
    v[0] = out[0]; v[1] = out[1]; v[2] = out[2];
    return 0;
}
