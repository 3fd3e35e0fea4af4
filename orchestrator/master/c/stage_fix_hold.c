/* The FixHold stage (stages/_position.py): at a fix point (k a multiple of `every`) v is
 * held, in between v becomes the fix held (one array shared with the Python stage). */
#include "niswarm_stage.h"

typedef struct {
    long every;   /* >= 2 */
    double *held; /* (m, 3) */
} nsw_fix_hold_state;

int nsw_stage_fix_hold(void *state, const nsw_point *p, double v[3])
{
    const nsw_fix_hold_state *s = state;
    double *held = s->held + 3 * p->i;
    if (p->k % s->every == 0) {
        held[0] = v[0]; held[1] = v[1]; held[2] = v[2];
    } else {
        v[0] = held[0]; v[1] = held[1]; v[2] = held[2];
    }
    return 0;
}
