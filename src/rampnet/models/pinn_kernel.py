"""RAMP-Net's batched network pass (values and reverse-mode Jacobian) as one compiled call.

:meth:`rampnet.models.pinn.PinnModel._network_jac` in NumPy is ~20 calls whatever the number
of stages m (each a few microseconds of dispatch and temporaries). Here the same pass is one
C function: the GEMMs go to scipy's BLAS through the function pointers that
``scipy.linalg.cython_blas`` exports (no linking: the library is the process's own), tanh is
an accurate branch-free expm1 formulation that the compiler vectorises (within a few ulp of
libm's; NumPy's tanh is as accurate), and the elementwise passes (tanh', the scaling of the
reverse rows) are plain loops. The arithmetic is the NumPy pass's, operation by operation:

  forward (float64), z1 = [z, 1] (m, nz + 1), each bias the last row of its layer:
      h_1 = tanh(z1 W_in'),  h_{l+1} = tanh([h_l, 1] W_l'),  N = [h_L, 1] W_out'
  reverse (``jacobian_dtype``, float32 or float64), rows (stage, output) stacked:
      G_L = W_out_rows * tanh'(h_L),  G_l = (G_{l+1} W_{l+1}) * tanh'(h_l),  J = G_1 W_in_rows

The source is built once per version into the rampnet build cache (``rampnet.native``);
where that fails (no compiler, no scipy BLAS) :func:`kernel` returns None, logs the reason
once, and the model keeps the NumPy pass (``PinnModel.network_pass``).
"""
from __future__ import annotations

import ctypes
import logging
from collections import Counter

import numpy as np

from rampnet.native import failure as native_failure
from rampnet.native import load_compiled

log = logging.getLogger(__name__)

SOURCE = r"""
#include <math.h>
#include <stdint.h>
#include <string.h>

/* the loops vectorise best with AVX-512 (tanh 2.5 ns per element against 13 with SSE2):
   one clone per instruction set, picked at load time (GCC on x86-64 ELF) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__ELF__)
#define RN_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define RN_CLONES
#endif

typedef void (*dgemm_fn)(const char *, const char *, const int *, const int *, const int *,
                         const double *, const double *, const int *, const double *,
                         const int *, const double *, double *, const int *);
typedef void (*sgemm_fn)(const char *, const char *, const int *, const int *, const int *,
                         const float *, const float *, const int *, const float *,
                         const int *, const float *, float *, const int *);

/* tanh: -e / (2 + e), e = expm1(-2|x|) (Cody-Waite reduction, Taylor to r^13 on
   |r| <= ln2 / 2), the sign of x; |x| > 20 gives +-1 (as libm), NaN stays NaN. */
static inline double rn_tanh(double x)
{
    double a = fabs(x);
    a = a > 20.0 ? 20.0 : a;
    double t = -2.0 * a;
    double y = t * 1.4426950408889634 + 6755399441055744.0; /* + 1.5 * 2^52: rounds */
    double kf = y - 6755399441055744.0;
    int64_t kb;
    memcpy(&kb, &y, 8);
    int64_t sb = ((kb - 0x4338000000000000LL) + 1023) << 52; /* 2^k, k = kf */
    double s;
    memcpy(&s, &sb, 8);
    double r = (t - kf * 6.93147180369123816490e-01) - kf * 1.90821492927058770002e-10;
    double p = 1.0 / 6227020800.0;
    p = 1.0 / 479001600.0 + r * p;
    p = 1.0 / 39916800.0 + r * p;
    p = 1.0 / 3628800.0 + r * p;
    p = 1.0 / 362880.0 + r * p;
    p = 1.0 / 40320.0 + r * p;
    p = 1.0 / 5040.0 + r * p;
    p = 1.0 / 720.0 + r * p;
    p = 1.0 / 120.0 + r * p;
    p = 1.0 / 24.0 + r * p;
    p = 1.0 / 6.0 + r * p;
    p = 0.5 + r * p;
    p = r + r * (r * p);                       /* expm1(r) */
    double e = s * p + (s - 1.0);              /* expm1(t) = 2^k (expm1(r) + 1) - 1 */
    return copysign(-e / (2.0 + e), x);
}

RN_CLONES void rampnet_tanh(double *v, long n)
{
    for (long i = 0; i < n; i++)
        v[i] = rn_tanh(v[i]);
}

/* row-major C (m x n, ldc) = A (m x k, lda) B (k x n, ldb) with column-major BLAS */
#define RM_GEMM(fn, T, m_, n_, k_, A, lda_, B, ldb_, C, ldc_) do {                       \
        int rm_m = (m_), rm_n = (n_), rm_k = (k_), rm_a = (lda_), rm_b = (ldb_);          \
        int rm_c = (ldc_);                                                                 \
        T rm_one = 1, rm_zero = 0;                                                         \
        fn("N", "N", &rm_n, &rm_m, &rm_k, &rm_one, (B), &rm_b, (A), &rm_a, &rm_zero, (C),  \
           &rm_c);                                                                         \
    } while (0)

/* dims: [nl (hidden layers), nz, x0 (first state column), no (outputs, 13), H_1 .. H_nl]
   w: [dgemm, gemm_j, W_in' ((nz+1) x H_1), W_l' ((H_l+1) x H_{l+1}) ..., W_out' ((H_nl+1) x no),
       W_out_rows (no x H_nl, J type), W_{l+1} rows (H_{l+1} x H_l, J type) ...,
       W_in_rows (H_1 x nz, J type)]
   work: doubles, m (nz + 1) + sum_l m (H_l + 1); jwork: J type, sum_l m H_l + 2 m no H_max.
   x (m x 13), u (m x 4) -> F (m x no), J (m x no x nz), z (m x nz);
   stats: [max |J|, 1 if F and J are finite else 0].
   a: [dims, w, x, u, work, jwork, F, J, z, stats] (one table per m: a call is two arguments);
   NAME_forward: the forward part alone (F, and stats[1] whether F is finite) */
#define PASS(NAME, T, GEMM_T)                                                              \
RN_CLONES static void NAME##_impl(void *const *a, int m, int forward_only)                 \
{                                                                                          \
    const int *dims = (const int *)a[0];                                                   \
    void *const *w = (void *const *)a[1];                                                  \
    const double *x = (const double *)a[2], *u = (const double *)a[3];                     \
    double *work = (double *)a[4];                                                         \
    T *jwork = (T *)a[5];                                                                  \
    double *F = (double *)a[6];                                                            \
    T *J = (T *)a[7];                                                                      \
    double *z = (double *)a[8], *stats = (double *)a[9];                                   \
    const int nl = dims[0], nz = dims[1], x0 = dims[2], no = dims[3];                       \
    const int *H = dims + 4;                                                               \
    const int nxs = 13 - x0;                                                               \
    dgemm_fn dgemm = (dgemm_fn)w[0];                                                       \
    GEMM_T gemm = (GEMM_T)w[1];                                                            \
    const double *const *wf = (const double *const *)(w + 2);   /* nl + 1 forward */       \
    const T *const *wr = (const T *const *)(w + 3 + nl);        /* nl + 1 reverse */       \
    int hmax = 0;                                                                          \
    for (int l = 0; l < nl; l++)                                                           \
        hmax = H[l] > hmax ? H[l] : hmax;                                                  \
    double *z1 = work;                                                                     \
    for (int s = 0; s < m; s++) {                                                          \
        double *row = z1 + (long)s * (nz + 1);                                             \
        for (int j = 0; j < nxs; j++)                                                      \
            row[j] = z[(long)s * nz + j] = x[(long)s * 13 + x0 + j];                       \
        for (int j = 0; j < 4; j++)                                                        \
            row[nxs + j] = z[(long)s * nz + nxs + j] = u[(long)s * 4 + j];                 \
        row[nz] = 1.0;                                                                     \
    }                                                                                      \
    /* forward: act_l (m x (H_l + 1)), the last column ones */                             \
    double *act[64];                                                                       \
    double *prev = z1;                                                                     \
    int kprev = nz + 1;                                                                    \
    double *next = z1 + (long)m * (nz + 1);                                                \
    for (int l = 0; l < nl; l++) {                                                         \
        int h = H[l];                                                                      \
        RM_GEMM(dgemm, double, m, h, kprev, prev, kprev, wf[l], h, next, h + 1);           \
        for (int s = 0; s < m; s++) {                                                      \
            rampnet_tanh(next + (long)s * (h + 1), h);                                     \
            next[(long)s * (h + 1) + h] = 1.0;                                             \
        }                                                                                  \
        act[l] = next;                                                                     \
        prev = next;                                                                       \
        kprev = h + 1;                                                                     \
        next += (long)m * (h + 1);                                                         \
    }                                                                                      \
    RM_GEMM(dgemm, double, m, no, kprev, prev, kprev, wf[nl], no, F, no);                  \
    int finite = 1;                                                                        \
    for (long i = 0; i < (long)m * no; i++)                                                \
        if (!(fabs(F[i]) <= 1.79e308)) finite = 0;                                         \
    if (forward_only) {                                                                    \
        stats[0] = 0.0;                                                                    \
        stats[1] = finite;                                                                 \
        return;                                                                            \
    }                                                                                      \
    /* tanh' = 1 - tanh^2 (m x H_l each) */                                                \
    T *d[64];                                                                              \
    T *jw = jwork;                                                                         \
    for (int l = 0; l < nl; l++) {                                                         \
        int h = H[l];                                                                      \
        d[l] = jw;                                                                         \
        for (int s = 0; s < m; s++)                                                        \
            for (int j = 0; j < h; j++) {                                                  \
                double a = act[l][(long)s * (h + 1) + j];                                  \
                jw[(long)s * h + j] = (T)(1.0 - a * a);                                    \
            }                                                                              \
        jw += (long)m * h;                                                                 \
    }                                                                                      \
    T *g = jw, *gn = jw + (long)m * no * hmax;                                             \
    int hl = H[nl - 1];                                                                    \
    for (int s = 0; s < m; s++)                                                            \
        for (int o = 0; o < no; o++) {                                                     \
            T *gr = g + ((long)s * no + o) * hl;                                           \
            const T *wo = wr[0] + (long)o * hl, *dl = d[nl - 1] + (long)s * hl;            \
            for (int j = 0; j < hl; j++)                                                   \
                gr[j] = wo[j] * dl[j];                                                     \
        }                                                                                  \
    for (int l = nl - 2; l >= 0; l--) {                                                    \
        int h = H[l], hn = H[l + 1];                                                       \
        RM_GEMM(gemm, T, m * no, h, hn, g, hn, wr[nl - 1 - l], h, gn, h);                  \
        for (int s = 0; s < m; s++)                                                        \
            for (int o = 0; o < no; o++) {                                                 \
                T *gr = gn + ((long)s * no + o) * h;                                       \
                const T *dl = d[l] + (long)s * h;                                          \
                for (int j = 0; j < h; j++)                                                \
                    gr[j] *= dl[j];                                                        \
            }                                                                              \
        T *tmp = g; g = gn; gn = tmp;                                                      \
    }                                                                                      \
    RM_GEMM(gemm, T, m * no, nz, H[0], g, H[0], wr[nl], nz, J, nz);                        \
    double big = 0.0;                                                                      \
    for (long i = 0; i < (long)m * no * nz; i++) {                                         \
        double a = fabs((double)J[i]);                                                     \
        if (!(a <= 1.79e308)) finite = 0;                                                  \
        else if (a > big) big = a;                                                         \
    }                                                                                      \
    stats[0] = big;                                                                        \
    stats[1] = finite;                                                                     \
}                                                                                          \
void NAME(void *const *a, int m) { NAME##_impl(a, m, 0); }                                 \
void NAME##_forward(void *const *a, int m) { NAME##_impl(a, m, 1); }

PASS(rampnet_pinn_pass_f64, double, dgemm_fn)
PASS(rampnet_pinn_pass_f32, float, sgemm_fn)
"""

#: compiler flags (part of the library's name): -O3 vectorises the tanh and the loops
#: (-fno-trapping-math lets it if-convert the clamp; FP exceptions are not trapped anyway);
#: no -ffast-math (the results must not depend on it)
FLAGS = ("-O3", "-fno-trapping-math")
#: the most hidden layers the pass takes (its fixed-size pointer tables)
MAX_LAYERS = 64

#: models built on the NumPy pass because this one was not available, by reason
FALLBACKS: Counter[str] = Counter()


def _blas_pointers() -> tuple[int, int]:
    """The addresses of scipy's ``dgemm`` and ``sgemm`` (``scipy.linalg.cython_blas``)."""
    from scipy.linalg import cython_blas

    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    out = []
    for name, real in (("dgemm", "cython_blas_d *"), ("sgemm", "cython_blas_s *")):
        cap = cython_blas.__pyx_capi__[name]
        sig = api.PyCapsule_GetName(cap)
        # the C signature the pass calls: (char *, char *, int * x 3, real *, ...) (LP64)
        want = "void (char *, char *, int *, int *, int *, "
        if not (sig.decode().startswith(want) and sig.decode().count(real) == 5
                and sig.decode().count("int *") == 6):
            raise RuntimeError(f"unexpected scipy {name} signature {sig!r}")
        out.append(api.PyCapsule_GetPointer(cap, sig))
    return out[0], out[1]


def _bind(path) -> tuple[ctypes.CDLL, int, int]:
    ptrs = _blas_pointers()
    lib = ctypes.CDLL(str(path))
    for fn in (lib.rampnet_pinn_pass_f64, lib.rampnet_pinn_pass_f32,
               lib.rampnet_pinn_pass_f64_forward, lib.rampnet_pinn_pass_f32_forward):
        fn.argtypes = [ctypes.c_void_p, ctypes.c_int]
        fn.restype = None
    lib.rampnet_tanh.argtypes = [ctypes.c_void_p, ctypes.c_long]
    lib.rampnet_tanh.restype = None
    return (lib, *ptrs)


def kernel() -> tuple[ctypes.CDLL, int, int] | None:
    """(the compiled library, dgemm address, sgemm address), or None where the pass cannot be
    built or bound here (the reason logged once per cache folder and compiler,
    :func:`rampnet.native.load_compiled`; see :func:`failure`)."""
    return load_compiled(SOURCE, "rampnet-pinn-pass", _bind, FLAGS,
                         what="compiled PINN network pass", log=log, level=logging.WARNING,
                         instead="using the NumPy pass")


def failure() -> str | None:
    """Why :func:`kernel` is None here (None while it is available or not tried yet)."""
    return native_failure(SOURCE, "rampnet-pinn-pass", FLAGS)


class NetworkPass:
    """The compiled pass bound to one model's folded weights (see the module doc).

    ``weights``: W_in' ((nz + 1) x H_1), the hidden W_l' ((H_l + 1) x H_{l+1}), W_out'
    ((H_L + 1) x 13), all float64, each bias its last row; ``reverse``: W_out_rows (13 x H_L),
    the hidden weights (H_{l+1} x H_l) from the last to the first, W_in_rows (H_1 x nz), all
    in ``dtype``. ``x0``: the first state column of z (0, or 3 without position input).
    Reused work buffers per m: not thread-safe (as the NumPy pass's workspace).
    """

    def __init__(self, weights: list[np.ndarray], reverse: list[np.ndarray], x0: int,
                 dtype) -> None:
        lib, dgemm, sgemm = kernel()
        self.dtype = np.dtype(dtype)
        f32 = self.dtype == np.float32
        self._fn = lib.rampnet_pinn_pass_f32 if f32 else lib.rampnet_pinn_pass_f64
        self._forward = (lib.rampnet_pinn_pass_f32_forward if f32
                         else lib.rampnet_pinn_pass_f64_forward)
        widths = [w.shape[1] for w in weights[:-1]]
        self.nl, self.nz, self.no = len(widths), weights[0].shape[0] - 1, weights[-1].shape[1]
        if not 1 <= self.nl <= MAX_LAYERS:
            raise ValueError(f"{self.nl} hidden layers (at most {MAX_LAYERS})")
        self._hold = ([np.ascontiguousarray(w, dtype=np.float64) for w in weights]
                      + [np.ascontiguousarray(w, dtype=self.dtype) for w in reverse])
        self._dims = np.array([self.nl, self.nz, x0, self.no, *widths], dtype=np.intc)
        self._ptrs = (ctypes.c_void_p * (2 + len(self._hold)))(
            dgemm, sgemm if f32 else dgemm, *(a.ctypes.data for a in self._hold))
        self._widths = widths
        self._work: dict = {}

    def _buffers(self, m: int) -> "_Buffers":
        b = self._work.get(m)
        if b is None:
            b = self._work[m] = _Buffers(self, m)
        return b

    def __call__(self, x: np.ndarray, u: np.ndarray):
        """N (m, 13) float64, J (m, 13, nz) ``dtype``, z (m, nz) float64 (fresh arrays), and
        (max |J|, all finite) of x (m, 13), u (m, 4) float64."""
        b = self._buffers(x.shape[0])
        np.copyto(b.x, x)
        np.copyto(b.u, u)
        self._fn(b.address, b.m)
        return b.F.copy(), b.J.copy(), b.z.copy(), (float(b.stats[0]), bool(b.stats[1]))

    def forward(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """N (m, 13) float64 of x (m, 13), u (m, 4) float64: the forward part alone (a
        fresh array; the buffers then hold its activations)."""
        b = self._buffers(x.shape[0])
        np.copyto(b.x, x)
        np.copyto(b.u, u)
        self._forward(b.address, b.m)
        return b.F.copy()

    def forward_entry(self, m: int) -> tuple:
        """The forward part over m rows as a C entry for a caller's own C code: (the
        function's address, its argument's address, then the x (m, 13) and u (m, 4) it
        reads, the N (m, 13) it writes, and for m = 1 the last hidden layer's activations
        (1, H_L) it leaves, else None); ``fn(arg, m)`` is :meth:`forward` without the
        copies. The buffers live as long as this pass."""
        b = self._buffers(m)
        fn = ctypes.cast(self._forward, ctypes.c_void_p).value
        # one row: the activations are contiguous (their ones column last)
        h = self._last_activations(m)[:, :-1] if m == 1 else None
        return fn, b.address, b.x, b.u, b.F, h

    def _last_activations(self, m: int) -> np.ndarray:
        """The view (m, H_L + 1) of the work buffer over m stages that holds the last hidden
        layer's activations (its last column ones)."""
        start = m * (self.nz + 1) + sum(m * (h + 1) for h in self._widths[:-1])
        h = self._widths[-1]
        return self._buffers(m).work[start:start + m * (h + 1)].reshape(m, h + 1)

    def last_activations(self, m: int) -> np.ndarray:
        """The last hidden layer's activations (m, H_L) of the latest call over m stages
        (a copy)."""
        return self._last_activations(m)[:, :-1].copy()


class _Buffers:
    """The inputs, outputs and intermediates of the pass for m stages, and the pointer table
    of a call (inputs copied in, outputs copied out: one ``ctypes`` address lookup costs
    more than a small copy)."""

    def __init__(self, p: NetworkPass, m: int) -> None:
        self.m = m
        n_work = m * (p.nz + 1) + sum(m * (h + 1) for h in p._widths)
        n_j = sum(m * h for h in p._widths) + 2 * m * p.no * max(p._widths)
        self.x, self.u = np.empty((m, 13)), np.empty((m, 4))
        self.work, self.jwork = np.empty(n_work), np.empty(n_j, p.dtype)
        self.F, self.J = np.empty((m, p.no)), np.empty((m, p.no, p.nz), p.dtype)
        self.z, self.stats = np.empty((m, p.nz)), np.empty(2)
        arrays = (p._dims, None, self.x, self.u, self.work, self.jwork, self.F, self.J, self.z,
                  self.stats)
        self.table = (ctypes.c_void_p * len(arrays))(
            *(ctypes.addressof(p._ptrs) if a is None else a.ctypes.data for a in arrays))
        self.address = ctypes.addressof(self.table)


__all__ = ["FALLBACKS", "SOURCE", "NetworkPass", "failure", "kernel"]
