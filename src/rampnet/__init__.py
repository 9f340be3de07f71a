"""rampnet: RAMP-Net (Sanyal & Roy, ICRA 2023) - PINN dynamics models in real-time quadrotor MPC."""


def __getattr__(name: str):
    # ``__version__`` is read from the installed metadata on first use: importlib.metadata
    # costs ~50 ms, paid by every command at start-up when read here (issue 32)
    if name != "__version__":
        raise AttributeError(f"module 'rampnet' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("rampnet")
    except PackageNotFoundError:  # running from a source tree that is not installed
        value = "0+unknown"
    globals()["__version__"] = value
    return value
