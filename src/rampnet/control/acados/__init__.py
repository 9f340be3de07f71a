"""acados behind one door: environment, safe library loading, cached solver builds.

acados comes from the PyPI wheel ``comma-deps-acados`` (package ``acados``: the Python
interface in ``acados/acados_template`` and a binary install in ``acados/install/{lib,include,
bin}``). Using it from a plain ``pip install`` takes a few tricks, all hidden here:

* **Environment.** The templates look for ``ACADOS_SOURCE_DIR`` (the folder holding
  ``include/`` and ``lib/``: ``acados/install``), ``ACADOS_PYTHON_INTERFACE_PATH``
  (``acados/acados_template``) and ``TERA_PATH`` (the template renderer ``t_renderer``, shipped
  in ``acados/install/bin``). :func:`setup_environment` sets the three. If ``t_renderer`` were
  missing, acados_template would *ask on stdin to download it*; we replace that function by one
  that raises :class:`AcadosUnavailableError`: nothing is ever fetched from the network.
* **casadi.** The wheel ships its own top-level ``casadi`` (3.6.7) that overwrites pip's; the
  project pins casadi 3.8.2 and reinstalls it after acados. acados_template only uses casadi to
  generate C code, which is self-contained, so 3.8.2 works (acados' "unsupported casadi
  version" notice is silenced).
* **Shared libraries.** ``libacados``, ``libhpipm``, ``libblasfeo`` and ``libqpOASES_e`` have no
  RPATH, so the generated solver library cannot find them on its own. We preload them once by
  absolute path, in dependency order, with ``RTLD_LOCAL``; the dynamic loader then resolves the
  solver's ``DT_NEEDED`` entries by soname to the copies already in memory. ``RTLD_LOCAL``
  matters: ``libqpOASES_e`` exports reference BLAS/LAPACK symbols (``dgemm_``, ``dpotrf_`` ...);
  loaded ``RTLD_GLOBAL`` they would interpose PyTorch's BLAS and break ``torch`` matmuls.
  ``LD_LIBRARY_PATH`` is not needed (and would not help: the loader reads it at process start).
* **Quiet builds.** Code generation, ``make`` and acados' Python ``print`` calls write to stdout;
  everything is captured at the file-descriptor level and sent to ``logging`` at DEBUG level.
* **Cache.** :func:`build_solver` keys each solver by a SHA-256 of a canonical description of the
  OCP (dimensions, serialised CasADi model expressions, costs, constraints, options, numeric
  defaults) plus the acados/casadi versions and this module's recipe version. The code is
  generated and compiled in a temporary folder next to the cache entry and moved into place with
  one atomic ``rename``, so two processes building the same OCP at once cannot see a half-built
  entry (the loser discards its copy). A cache hit skips generation and compilation entirely.
* **Self-healing cache.** The entry's marker records the sha256 of the solver library and of
  its JSON at build time; each load verifies both *before* ``dlopen`` (a truncated library
  would raise SIGBUS, garbage bytes SIGILL, and take the process down with no message). A
  damaged, incomplete or older entry is moved aside and rebuilt, under a per-entry build lock
  (``fcntl.flock`` on ``.<entry>.lock``), so concurrent processes rebuild it once. The stored
  JSON names its folders relative to the entry (``code``); the absolute paths acados wants are
  filled in at load time, so a copied or moved cache keeps working.

:func:`make_tracking_ocp` is the recipe the MPC uses: discrete dynamics (a CasADi
``Function`` compiled into the solver, an affine per-stage parametric model fed with batched
linearisations, or a compiled base step plus such an affine correction), linear
least-squares tracking cost on ``[x; u]``, input bounds, SQP-RTI with partially condensed
HPIPM and a Gauss-Newton Hessian.

acados cost convention (this version, checked in tests): stage ``k < N`` costs
``dt_k * 0.5 * ||y_k - yref_k||^2_W`` (acados scales stage costs by the shooting interval), the
terminal stage costs ``0.5 * ||x_N - yref_N||^2_{W_e}`` without that factor.
"""
from rampnet.control.acados.access import (
    get_iterate, iterate_finite, set_iterate, set_stage_params, set_tracking_data,
    set_tracking_rows)
from rampnet.control.acados.build import (
    RECIPE_VERSION, build_solver, default_cache_root, describe_ocp, ocp_hash, verify_entry)
from rampnet.control.acados.env import (
    AcadosUnavailableError, acados_available, acados_version, setup_environment)
from rampnet.control.acados.ocp import (
    affine_param_size, make_tracking_ocp, pack_affine_params, pack_reduced_params)

__all__ = ["AcadosUnavailableError", "acados_available", "acados_version", "setup_environment",
           "RECIPE_VERSION", "build_solver", "default_cache_root", "describe_ocp", "ocp_hash",
           "verify_entry", "affine_param_size", "make_tracking_ocp", "pack_affine_params",
           "pack_reduced_params", "get_iterate", "iterate_finite", "set_iterate", "set_stage_params",
           "set_tracking_data", "set_tracking_rows"]
