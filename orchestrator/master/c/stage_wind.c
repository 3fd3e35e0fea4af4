/* The WindField stage (stages/_wind.py), on PLANT_INPUTS: writes this point's wind row
 * (sampled in Python, in point order, before the call) to agent i's plant inputs
 * wind.x/y/z with the plant's own fmi2SetReal; returns its status when above
 * fmi2Warning (the loop reports it), else 0. */
#include "niswarm_stage.h"

typedef int (*nsw_set_real)(void *, const unsigned int *, size_t, const double *);

typedef struct {
    void *const *fns;                /* (m) each plant's fmi2SetReal */
    void *const *comps;              /* (m) its component */
    const unsigned int *const *vrs;  /* (m) the value references of wind.x/y/z */
    size_t size;                     /* values per agent (3) */
    const double *rows;              /* (count, m, size): this call's points [m/s] */
} nsw_wind_state;

int nsw_stage_wind(void *state, const nsw_point *p, double v[3])
{
    (void)v;
    const nsw_wind_state *s = state;
    const size_t i = p->i;
    const int st = ((nsw_set_real)s->fns[i])(s->comps[i], s->vrs[i], s->size,
                                             s->rows + ((size_t)p->j * p->m + i) * s->size);
    return st > 1 ? st : 0;
}
