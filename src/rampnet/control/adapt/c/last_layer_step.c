/* Last-layer adaptation's whole control step (rampnet/control/adapt/last_layer.py, whose
   Python path is the reference and the fallback, equal to 1e-12): the measurement update
   (the prediction's symbolic part, the residual, its checks, the angular Kalman filter, the
   shared RLS) and the offsets over the horizon. Compiled after window.c, shared_rls.c and
   the CasADi-generated code of rn_stage (the model's symbolic step, or no_stage.c) and
   rn_kf (kalman.py's filter).

   p: the window's slots (window.c), and p[20] lp [gate, max_acc, max_ang, p0a, angular, H,
   n, lam, r2, prior2, bound, has_stage], p[21] P ((H+1)^2), p[22] Theta ((H+1) x 3), p[23]
   kf x (3), p[24] kf P (3), p[25] h at the window's start (H), p[26] h at the stages
   (n x H), p[27] work (3 (H+1)), p[28] the generated functions' w, p[29] their iw, p[30]
   pred (13), p[31] c (13: the prediction's numeric part, else 0), p[7] D (13 n), p[8] a0
   (6); par = p[12] [dt, tol] */

/* generated (last_layer.py): the symbolic step (xo, ub) -> pred and the angular filter
   (x, P, y) -> (x+, P+), and their work sizes */
int rn_stage(const double **arg, double **res, long long *iw, double *w, int mem);
int rn_stage_work(long long *sz_arg, long long *sz_res, long long *sz_iw, long long *sz_w);
int rn_kf(const double **arg, double **res, long long *iw, double *w, int mem);
int rn_kf_work(long long *sz_arg, long long *sz_res, long long *sz_iw, long long *sz_w);
int rampnet_shared_rls(int n, int m, double *P, double *Theta, const double *phi,
                       const double *y, double lam, double r2, double prior2, double bound,
                       double *work);

/* with a window (have): the update; then the offsets. Returns the update code (0: no
   update, else window.py's), -1 on a failure of a generated function */
int rampnet_ll_update(void **p, int have)
{
    const double *lp = (const double *)p[20], *par = (const double *)p[12];
    double *P = (double *)p[21], *Th = (double *)p[22], *kx = (double *)p[23];
    double *kP = (double *)p[24], *work = (double *)p[27], *pred = (double *)p[30];
    double *counts = (double *)p[9], *D = (double *)p[7], *a0 = (double *)p[8];
    double *gw = (double *)p[28];
    long long *giw = (long long *)p[29];
    const double *x = (const double *)p[10], *c = (const double *)p[31];
    const double *hs = (const double *)p[26];
    const double dt = par[0], gate = lp[0], lim_a = lp[1], lim_w = lp[2];
    const int angular = (int)lp[4], H = (int)lp[5], n = (int)lp[6], nphi = H + 1;
    int code = 0;
    if (have) {
        if ((int)lp[11]) {
            const double *arg[2] = {(const double *)p[18], (const double *)p[19]};
            double *res[1] = {pred};
            if (rn_stage(arg, res, giw, gw, 0)) return -1;
        } else {
            for (int i = 0; i < 13; i++) pred[i] = 0.0;
        }
        double y[6];
        for (int i = 0; i < 6; i++) y[i] = (x[7 + i] - (pred[7 + i] + c[7 + i])) / dt;
        int ny = angular ? 6 : 3;
        double big = 0.0;
        for (int i = 0; i < ny; i++) big = fabs(y[i]) > big ? fabs(y[i]) : big;
        if (!rn_all_finite(y, ny)) {
            code = RN_REJECTED_NONFINITE;
        } else if (big > gate) {
            code = RN_REJECTED_GATE;
        } else {
            if (angular) {
                double kn[6];
                const double *ka[3] = {kx, kP, y + 3};
                double *kr[2] = {kn, kn + 3};
                if (rn_kf(ka, kr, giw, gw, 0)) return -1;
                memcpy(kx, kn, 3 * sizeof(double));
                memcpy(kP, kn + 3, 3 * sizeof(double));
            }
            double *phi = work;
            memcpy(phi, p[25], H * sizeof(double));
            phi[H] = 1.0;
            int ok = rampnet_shared_rls(nphi, 3, P, Th, phi, y, lp[7], lp[8], lp[9], lp[10],
                                        work + nphi);
            ok = ok && rn_all_finite(kx, 3) && rn_all_finite(kP, 3);
            if (!ok) {  /* reset to the prior */
                for (long i = 0; i < (long)nphi * nphi; i++) P[i] = 0.0;
                for (int i = 0; i < nphi; i++) P[(long)i * nphi + i] = lp[9];
                for (int i = 0; i < 3 * nphi; i++) Th[i] = 0.0;
                for (int i = 0; i < 3; i++) { kx[i] = 0.0; kP[i] = lp[3]; }
                code = RN_RESET;
            } else {
                code = RN_UPDATED;
            }
        }
        rn_count(counts, code);
    }
    int clipped = 0;
    const double *bias = Th + 3 * H;
    for (int k = 0; k < n; k++) {
        const double *h = hs + (long)k * H;
        double a[6];
        for (int j = 0; j < 3; j++) {
            double acc = bias[j];
            for (int i = 0; i < H; i++) acc += h[i] * Th[3 * i + j];
            a[j] = acc;
            a[3 + j] = angular ? kx[j] : 0.0;
        }
        for (int j = 0; j < 6; j++) {
            double lim = j < 3 ? lim_a : lim_w;
            if (fabs(a[j]) > lim) { clipped = 1; a[j] = a[j] > 0 ? lim : -lim; }
        }
        double *d = D + 13L * k;
        for (int j = 0; j < 13; j++) d[j] = 0.0;
        for (int j = 0; j < 3; j++) {
            d[j] = 0.5 * dt * dt * a[j];
            d[7 + j] = dt * a[j];
            d[10 + j] = dt * a[3 + j];
        }
        if (k == 0) memcpy(a0, a, 6 * sizeof(double));
    }
    if (clipped) counts[RN_COUNT_CLIPPED] += 1.0;
    return code;
}

/* window, the features and the numeric part at its start from the model's compiled entry
   (p[32] its function, p[33] its argument, p[34] its x (13), p[35] its u (4), p[36] the
   value (13) and p[37] the features (H) it writes), and update: one call */
int rampnet_ll_step_entry(void **p, double t)
{
    int have = rn_window_entry(p, t, 32, (double *)p[31]);
    if (have)
        memcpy(p[25], p[37], (int)((const double *)p[20])[5] * sizeof(double));
    return rampnet_ll_update(p, have);
}

/* the work sizes of the two generated functions: [0..3] rn_stage's, [4..7] rn_kf's */
int rampnet_ll_work(long long *out)
{
    rn_stage_work(out, out + 1, out + 2, out + 3);
    rn_kf_work(out + 4, out + 5, out + 6, out + 7);
    return 0;
}
