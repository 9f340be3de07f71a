"""Shared test fixtures, and a check at the end of the run that no test truncated a file
this process has mapped (a shared library damaged in place ends the run by SIGBUS at exit,
after every test passed: CI exit 135)."""
import os
import signal
import stat

import pytest
import torch
from helpers import patch_everywhere, work_started


@pytest.fixture
def one_torch_thread():
    """Run a test with one torch thread (timings and small matmuls; the machine has 2 cores)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture
def no_work(monkeypatch):
    """Any training, flight or sweep fails the test: the checks must refuse before work starts.
    A test file that guards more entry points overrides it, asking for this one."""
    import rampnet.experiments as experiments
    import rampnet.flightspec as flightspec
    import rampnet.registry as registry

    for mod, name in ((registry, "train"), (flightspec, "run_flight"),
                      (experiments, "run_sweep")):
        patch_everywhere(monkeypatch, mod, name, work_started)  # rampnet.cli's too


@pytest.fixture
def default_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt) during a test that sends SIGINT to
    this process, whatever the run inherited: a suite started as a background job from a
    script has SIGINT ignored, and Python then never installs its handler."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def truncated_mappings(maps: str = "/proc/self/maps") -> list[str]:
    """Files mapped by this process that now end before one of their mappings begins: cut in
    place (a file replaced by a rename keeps the mapped one whole), so touching those pages
    raises SIGBUS. (A segment's mapping may run past the end of an intact file, so only a
    mapping that begins at or past the end counts.)"""
    try:
        lines = open(maps).read().splitlines()
    except OSError:  # not Linux: nothing to check
        return []
    bad = set()
    for line in lines:
        parts = line.split(maxsplit=5)
        # only readable mappings: the loader's PROT_NONE reservations ("---p") may lie past
        # the end of an intact file and are never touched
        if (len(parts) < 6 or parts[4] == "0" or not parts[5].startswith("/")
                or not parts[1].startswith("r")):
            continue
        span, offset, path = parts[0], int(parts[2], 16), parts[5]
        try:  # the mapped file itself, even where its name was since replaced or deleted
            st = os.stat(f"/proc/self/map_files/{span}")
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode) and (st.st_size == 0 or st.st_size <= offset):
            bad.add(path)
    return sorted(bad)


def pytest_sessionfinish(session, exitstatus):
    bad = truncated_mappings()
    if bad:
        session.config.pluginmanager.get_plugin("terminalreporter").write_line(
            "ERROR: a test truncated files this process has mapped; the interpreter will "
            "die by SIGBUS at exit: " + ", ".join(bad), red=True)
        session.exitstatus = 1
