/* niswarm: one radio link of a channel bank (stages/_channel.py, ChannelBank).
 *
 * Link n at point k (e = k - first): when arrives[(k - k0) n_links + n] the held value
 * takes the message v; with a ring (slots > 1) the held value goes into slot e mod slots
 * (every slot at the first point with fill_first) and the link delivers slot
 * (e - latency[n]) mod slots; without one it delivers the held value (received is held).
 * The masks are drawn in Python (ChannelBank.prepare) for this call's points; held, ring
 * and received are the Python bank's arrays.  Copies only: no arithmetic.
 */
#ifndef NISWARM_CHANNEL_H
#define NISWARM_CHANNEL_H

#include <stdint.h>
#include <stddef.h>

typedef struct {
    int64_t k0;                    /* first point of this call's masks */
    int64_t first;                 /* the bank's first point */
    int64_t slots;                 /* max latency + 1 */
    int64_t fill_first;            /* the first message fills every slot */
    int64_t n;                     /* links */
    const unsigned char *arrives;  /* (count, n) */
    const int64_t *latency;        /* (n,) */
    double *held;                  /* (n, 3) */
    double *ring;                  /* (slots, n, 3) */
    double *received;              /* (n, 3); held when slots == 1 */
} nsw_channel;

/* Link `link` sends v at point k; returns the 3 values it delivers at k. */
static inline const double *nsw_channel_send(const nsw_channel *c, long k, size_t link,
                                             const double v[3])
{
    const size_t n = (size_t)c->n;
    double *h = c->held + 3 * link;
    if (c->arrives[(size_t)(k - c->k0) * n + link]) {
        h[0] = v[0]; h[1] = v[1]; h[2] = v[2];
    }
    if (c->slots == 1) return h;
    const int64_t e = (int64_t)k - c->first, slots = c->slots;
    if (e == 0 && c->fill_first) {
        for (int64_t s = 0; s < slots; ++s) {
            double *r = c->ring + ((size_t)s * n + link) * 3;
            r[0] = h[0]; r[1] = h[1]; r[2] = h[2];
        }
    } else {
        double *r = c->ring + ((size_t)(e % slots) * n + link) * 3;
        r[0] = h[0]; r[1] = h[1]; r[2] = h[2];
    }
    int64_t slot = (e - c->latency[link]) % slots;
    if (slot < 0) slot += slots;
    const double *r = c->ring + ((size_t)slot * n + link) * 3;
    double *out = c->received + 3 * link;
    out[0] = r[0]; out[1] = r[1]; out[2] = r[2];
    return out;
}

#endif
