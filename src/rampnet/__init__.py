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


def _no_home_folder_made() -> None:
    """matplotlib makes ``$HOME/.config/matplotlib`` and ``$HOME/.cache/matplotlib`` with every
    missing folder above them, so a ``HOME`` that does not exist (``HOME=/a/b/c``) was made,
    folders deep. There its folder is one under the system's temporary folder instead
    (``MPLCONFIGDIR``: one folder, which matplotlib makes); rampnet's own cache refuses such a
    home (:func:`rampnet.native.default_cache_root`)."""
    import os

    home = os.environ.get("HOME")
    if home and "MPLCONFIGDIR" not in os.environ and not os.path.isdir(home):
        import tempfile

        os.environ["MPLCONFIGDIR"] = os.path.join(tempfile.gettempdir(),
                                                  f"rampnet-matplotlib-{os.getuid()}")


_no_home_folder_made()
