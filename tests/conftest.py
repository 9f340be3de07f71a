"""Shared test fixtures."""
import signal

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """Run a test with one torch thread (timings and small matmuls; the machine has 2 cores)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture
def default_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt) during a test that sends SIGINT to
    this process, whatever the run inherited: a suite started as a background job from a
    script has SIGINT ignored, and Python then never installs its handler."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)
