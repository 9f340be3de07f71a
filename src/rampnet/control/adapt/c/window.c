/* The measurement window of rampnet's adaptation (rampnet/control/adapt/window.py), shared by
   every compiled step. Compiled after the prelude of window.py (RN_COUNT_*, the update codes).

   The pointer table p: [0] t (cap), [1] x (cap x 13), [2] u (cap x 4), [3] long long
   [start, end, cap], [9] counts (RN_NCOUNTS), [10] x_in (13), [11] u_in (4), [12] par [dt,
   tol, ...], [18] xo (13), [19] ub (4): the window's start. The rest is the step's. */
#include <float.h>
#include <math.h>
#include <string.h>

static int rn_all_finite(const double *v, int n)
{
    for (int i = 0; i < n; i++)
        if (!(fabs(v[i]) <= DBL_MAX)) return 0;
    return 1;
}

int rampnet_adapt_record(void **p, double t)
{
    double *rt = (double *)p[0], *rx = (double *)p[1], *ru = (double *)p[2];
    long long *ix = (long long *)p[3];
    const double *x = (const double *)p[10], *u = (const double *)p[11];
    if (ix[1] > ix[0] && t <= rt[ix[1] - 1]) ix[0] = ix[1] = 0;  /* time went back */
    if (!rn_all_finite(x, 13) || !rn_all_finite(u, 4)) return 0;
    if (ix[1] == ix[2]) {  /* full: the newest half to the front */
        long long keep = ix[1] - ix[0];
        if (keep > ix[2] / 2) { ix[0] = ix[1] - ix[2] / 2; keep = ix[1] - ix[0]; }
        memmove(rt, rt + ix[0], keep * sizeof(double));
        memmove(rx, rx + 13 * ix[0], 13 * keep * sizeof(double));
        memmove(ru, ru + 4 * ix[0], 4 * keep * sizeof(double));
        ix[0] = 0; ix[1] = keep;
    }
    long long i = ix[1];
    rt[i] = t;
    memcpy(rx + 13 * i, x, 13 * sizeof(double));
    memcpy(ru + 4 * i, u, 4 * sizeof(double));
    ix[1] = i + 1;
    return 1;
}

/* the window of the model step ending at (t, x_in): 1 and its start state and mean
   command in p[18], p[19]; 0 where there is none (a non-finite x_in counted) */
int rampnet_adapt_window(void **p, double t)
{
    double *rt = (double *)p[0], *rx = (double *)p[1], *ru = (double *)p[2];
    long long *ix = (long long *)p[3];
    double *counts = (double *)p[9], *par = (double *)p[12];
    double *xo = (double *)p[18], *ub = (double *)p[19];
    if (!rn_all_finite((const double *)p[10], 13)) {
        counts[RN_COUNT_REJECTED_NONFINITE] += 1.0;
        return 0;
    }
    double t0 = t - par[0];
    long long i = ix[0];
    while (i < ix[1] && rt[i] < t0 - par[1]) i++;
    ix[0] = i;
    if (!(i < ix[1] && fabs(rt[i] - t0) <= par[1])) return 0;
    long long k = ix[1] - i;
    for (int j = 0; j < 4; j++) {
        double acc = ru[4 * i + j];
        for (long long r = i + 1; r < ix[1]; r++) acc += ru[4 * r + j];
        ub[j] = acc / (double)k;
    }
    memcpy(xo, rx + 13 * i, 13 * sizeof(double));
    return 1;
}

/* the counters an update code adds to (window.py's COUNTED) */
static void rn_count(double *counts, int code)
{
    if (code == RN_UPDATED) counts[RN_COUNT_UPDATES] += 1.0;
    else if (code == RN_RESET) {
        counts[RN_COUNT_UPDATES] += 1.0;
        counts[RN_COUNT_RESETS] += 1.0;
    }
    else if (code == RN_REJECTED_GATE) counts[RN_COUNT_REJECTED_GATE] += 1.0;
    else if (code == RN_REJECTED_NONFINITE) counts[RN_COUNT_REJECTED_NONFINITE] += 1.0;
}

/* the window, then (where it has one) a model's compiled entry at its start: p[e] its
   function, p[e + 1] its argument, p[e + 2] its x (13), p[e + 3] its u (4), p[e + 4] the
   value (13) it writes, copied to c */
typedef void (*rn_entry_fn)(void *, int);
static int rn_window_entry(void **p, double t, int e, double *c)
{
    int have = rampnet_adapt_window(p, t);
    if (have) {
        memcpy(p[e + 2], p[18], 13 * sizeof(double));
        memcpy(p[e + 3], p[19], 4 * sizeof(double));
        ((rn_entry_fn)p[e])(p[e + 1], 1);
        memcpy(c, p[e + 4], 13 * sizeof(double));
    }
    return have;
}
