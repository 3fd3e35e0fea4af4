/* The decentralised links (stages/_links.py LinkNetwork, on XI): for row i, every link
 * j -> i sends agent j's measured position (p->meas, rows of p->width), then
 * xi_i = sum over L_f's stored entries of row i, in CSR order from 0, of data * z (z: agent
 * i's own measured position on the diagonal, else what the entry's link delivers), plus
 * b_i: LinkNetwork.compute's products, row sums and np.add.  Row i touches only the links
 * whose sink is i (threads split rows). */
#include "niswarm_stage.h"
#include "niswarm_channel.h"

typedef struct {
    nsw_channel channel;        /* one link per directed link of the network */
    const int64_t *in_ptr;      /* (m + 1,): the links of sink i are in_links[in_ptr[i] ..] */
    const int64_t *in_links;
    const int64_t *source;      /* (links,) the source agent of each link */
    const int64_t *indptr;      /* (m + 1,) the graph in force, CSR */
    const int64_t *entry_link;  /* (nnz,) the link of each stored entry, -1 on the diagonal */
    const double *data;         /* (nnz,) */
} nsw_links_state;

int nsw_stage_links(void *state, const nsw_point *p, double v[3])
{
    const nsw_links_state *s = state;
    const nsw_channel *c = &s->channel;
    const size_t i = p->i, w = p->width;
    for (int64_t q = s->in_ptr[i]; q < s->in_ptr[i + 1]; ++q) {
        const size_t n = (size_t)s->in_links[q];
        nsw_channel_send(c, p->k, n, p->meas + (size_t)s->source[n] * w);
    }
    double acc[3] = {0.0, 0.0, 0.0};
    for (int64_t jj = s->indptr[i]; jj < s->indptr[i + 1]; ++jj) {
        const double a = s->data[jj];
        const int64_t n = s->entry_link[jj];
        const double *z = n < 0 ? p->meas + i * w : c->received + 3 * (size_t)n;
        acc[0] += a * z[0];
        acc[1] += a * z[1];
        acc[2] += a * z[2];
    }
    v[0] = acc[0] + p->b[0];
    v[1] = acc[1] + p->b[1];
    v[2] = acc[2] + p->b[2];
    return 0;
}
