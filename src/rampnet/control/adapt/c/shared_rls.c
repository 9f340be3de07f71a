/* Last-layer adaptation's shared-covariance RLS step (rampnet/control/adapt/last_layer.py,
   SharedRls: its NumPy update is the reference and the fallback, equal to 1e-12).

   The NumPy update is ten calls over the 129 x 129 covariance (a GEMV, a BLAS rank-1
   update, the diagonal's bound and the forgetting as two more passes). Here it is one
   function: the GEMV, then the rank-1 update, the forgetting and the bound fused into one
   pass over P (the bound's row and column scalings follow from the new diagonal, which the
   pass needs first: it is computed from the GEMV). No library offers this fused step. */
#include <math.h>
/* the loops vectorise best with AVX-512 or AVX2: one clone per instruction set, picked at
   load time (GCC on x86-64 ELF), as in the PINN pass */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__)
#define RN_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define RN_CLONES
#endif

/* y = Theta^T phi: one RLS step with one covariance for the m outputs (Neural-Fly's law),
   forgetting lam, each diagonal of P bounded by prior2, Theta projected onto the Frobenius
   ball of radius bound. P (n x n, row-major, symmetric), Theta (n x m, row-major) in place;
   work: 2n doubles. Returns 1 when the step is finite (below), else 0.

     Pphi = P phi,  K = Pphi / (lam r2 + phi' Pphi),  Theta += K (y - Theta' phi)',
     P_ij <- (P_ij - K_i Pphi_j) w_i w_j,  w_i = 1 / sqrt(lam max(d_i / (lam prior2), 1)),
     d_i = P_ii - K_i Pphi_i (the new diagonal before forgetting).

   P phi is taken as P' phi (P is symmetric): the inner loop then runs along rows without a
   reduction and vectorises. Finite: Theta's norm, Pphi, s and w. With P finite before the
   step these make every new P_ij finite (a covariance's |P_ij| <= max_i P_ii <= prior2 /
   lam); P starts finite and a non-finite step resets it, so checking P itself is not
   needed. */
RN_CLONES
int rampnet_shared_rls(int n, int m, double *P, double *Theta, const double *phi,
                       const double *y, double lam, double r2, double prior2, double bound,
                       double *work)
{
    double *Pphi = work, *w = work + n;
    for (int i = 0; i < n; ++i)
        Pphi[i] = 0.0;
    for (int j = 0; j < n; ++j) {
        const double *row = P + (long)j * n;
        double pj = phi[j];
        for (int i = 0; i < n; ++i)
            Pphi[i] += row[i] * pj;
    }
    double s = lam * r2;
    for (int i = 0; i < n; ++i)
        s += phi[i] * Pphi[i];
    double norm2 = 0.0;
    for (int k = 0; k < m; ++k) {
        double pred = 0.0;
        for (int i = 0; i < n; ++i)
            pred += phi[i] * Theta[(long)i * m + k];
        double e = (y[k] - pred) / s;
        for (int i = 0; i < n; ++i) {
            double t = Theta[(long)i * m + k] + Pphi[i] * e;
            Theta[(long)i * m + k] = t;
            norm2 += t * t;
        }
    }
    double norm = sqrt(norm2);
    int finite = isfinite(norm) && isfinite(s);
    if (norm > bound) {
        double c = bound / norm;
        for (long i = 0; i < (long)n * m; ++i)
            Theta[i] *= c;
    }
    double lp = lam * prior2;
    for (int i = 0; i < n; ++i) {
        double d = P[(long)i * n + i] - Pphi[i] / s * Pphi[i];
        double scale = d / lp > 1.0 ? d / lp : 1.0;
        w[i] = 1.0 / sqrt(lam * scale);
        finite = finite && isfinite(Pphi[i]) && isfinite(w[i]);
    }
    for (int i = 0; i < n; ++i) {
        double *row = P + (long)i * n;
        double ki = Pphi[i] / s, wi = w[i];
        for (int j = 0; j < n; ++j)
            row[j] = (row[j] - ki * Pphi[j]) * (wi * w[j]);
    }
    return finite;
}
