/* The agents' own radio links (stages/_uplink.py RadioLink on MEASURED: v is agent i's
 * measured position; stages/_downlink.py CommandDownlink on PLANT_COMMAND: v is the command
 * agent i applies): link i of the bank sends v and v becomes what the link delivers. */
#include "niswarm_stage.h"
#include "niswarm_channel.h"

int nsw_stage_channel(void *state, const nsw_point *p, double v[3])
{
    const double *r = nsw_channel_send((const nsw_channel *)state, p->k, p->i, v);
    v[0] = r[0]; v[1] = r[1]; v[2] = r[2];
    return 0;
}
