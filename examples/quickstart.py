# %% [markdown]
# # rampnet quickstart, as notebook cells
#
# Collect a tiny dataset D, fit a GP on it (seconds), fly nominal MPC and GP-MPC on the
# paper's disturbed plant, print what each step produced and save a plot of both flights.
# Open it in Jupyter / VS Code (the `# %%` markers are cells) or run it whole:
#
#     python examples/quickstart.py [OUT]      # OUT default: runs/quickstart
#
# About 10 s on a 2-core box (7-11 s measured). Units: m, m/s, s, N (README "Conventions").

# %%
import logging
import sys
from pathlib import Path

from rampnet.collect import CollectConfig, collect
from rampnet.flightspec import FlightSpec, run_flight
from rampnet.registry import train

logging.basicConfig(level=logging.INFO, format="%(message)s")
log = logging.getLogger("quickstart")
out = Path(sys.argv[1] if len(sys.argv) > 1 and not sys.argv[1].startswith("-")
           else "runs/quickstart")
out.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. Dataset D: one circle (r = 3 m) at two speeds, a nominal MPC with excitation

# %%
data = collect(CollectConfig(radii=(3.0,), speeds=(0.75, 1.5)))
data.save(out / "D.npz")
log.info("%r", data)   # TransitionDataset(M transitions over dt = 0.05 s, 2 flights, ...)

# %% [markdown]
# ## 2. A GP of the residual acceleration (preset "quick": no optimiser restarts)

# %%
gp = train("gp", out / "D.npz", out / "gp.safetensors", preset="quick", seed=0,
           progress=False)
log.info("%r", gp)     # Trained(gp -> gp.safetensors: ... val residual RMSE x/y/z ...)

# %% [markdown]
# ## 3. Fly nominal MPC and GP-MPC on the same reference and plant (12 s circle at 1 m/s)

# %%
results = {}
for name, model in (("nominal-mpc", None), ("gp-mpc", str(out / "gp.safetensors"))):
    spec = FlightSpec(controller=name, speed=1.0, duration=12.0, model_file=model)
    results[name] = run_flight(spec, out / name)   # writes flight.npz, flight.png, summary.json
    log.info("%r", results[name])        # FlightResult(... ok, rmse R m, ...)
    log.info("%r", results[name].log)    # FlightLog(... K steps over 12.00 s, ...)

# %% [markdown]
# ## 4. A plot of one flight (3-D / top paths, error over time, thrusts)

# %%
from rampnet.plots import plot_flight  # noqa: E402 - a cell of its own

png = plot_flight(results["gp-mpc"].log, out / "gp-mpc.png")
log.info("plot: %s", png)
# In a notebook: from IPython.display import Image; Image(filename=png)
