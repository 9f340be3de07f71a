"""Paper Table III: seconds per model step, measured (a sweep task, ``latency``)."""
from __future__ import annotations

import numpy as np

from rampnet.benchreport import time_call
from rampnet.blas import limit_threads
from rampnet.errors import ConfigError, check_hidden, check_seed
from rampnet.flightspec import resolve_airframe
from rampnet.integrators import euler_step, rk4_step
from rampnet.learning.dataset import synthetic_dataset
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import Airframe


def latency_table(repeats: int = 2000, T: float = 0.05, hidden=(128, 128, 128, 128), N: int = 20,
                  seed: int = 0, airframe: dict | None = None) -> dict:
    """Seconds per model step over ``T`` (paper Table III), one thread, NumPy float64, on
    ``airframe`` (an :meth:`Airframe.to_dict`; None: the Hummingbird, the paper's vehicle).

    Euler and RK4 take one step of the nominal ODE (Eq. 8) over T, RK45 is scipy's adaptive
    ``solve_ivp`` (rtol 1e-6, atol 1e-9); ``ramp-net`` is one forward pass of a PINN of the
    paper's size (untrained weights cost the same time as trained ones) through
    :class:`rampnet.models.pinn.PinnModel`; ``ramp-net linearize N`` is the value + Jacobian
    pass of N stages that the MPC does per iteration. Same method as ``bench/bench_latency.py``.
    """
    hidden = check_hidden("table3.hidden", hidden)  # before any weight is allocated
    for name, v, lo, hi in (("repeats", repeats, 1, 10**6), ("N", N, 1, 200)):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(f"table3.{name}", v, f"an integer in [{lo}, {hi}]")
    if not (isinstance(T, (int, float)) and 0 < T <= 1):
        raise ConfigError("table3.T", T, "a step in (0, 1] s")
    check_seed("seed", seed)
    af = Airframe.from_dict(resolve_airframe(airframe))  # the one default of a run's vehicle
    import torch
    from scipy.integrate import solve_ivp

    # torch: only the latency benchmark pays it
    from rampnet.models.pinn import PinnModel
    from rampnet.models.pinn_net import PinnNet

    with limit_threads(1):  # the paper's one-thread timings
        ds = synthetic_dataset(max(N, 200), T, af, seed=seed)
        x, u = ds.x[0].copy(), ds.u[0].copy()

        def f(xx, uu):
            return nominal_ode(xx, uu, af)

        torch.manual_seed(seed)
        net = PinnNet(T, tuple(hidden))
        net.fit_normalisation(np.full(len(ds), T), ds.x, ds.u, af)
        model = PinnModel(net, af, T)
        xs, us = ds.x[:N], ds.u[:N]
        rows = {
            "ramp-net": time_call(lambda: model.step(x, u), repeats),
            "euler": time_call(lambda: euler_step(f, x, u, T), repeats),
            "rk4": time_call(lambda: rk4_step(f, x, u, T), repeats),
            "rk45": time_call(lambda: solve_ivp(lambda t, xx: f(xx, u), (0.0, T), x, method="RK45",
                                            rtol=1e-6, atol=1e-9).y[:, -1],
                          max(20, repeats // 10)),
            f"ramp-net linearize N={N}": time_call(lambda: model.linearize(xs, us), repeats),
        }
    return rows
