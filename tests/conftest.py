"""Shared test helpers."""

import signal
from collections.abc import Iterator

import pytest
from netns import Lab, lab_or_skip


@pytest.fixture(autouse=True, scope="session")
def _ctrl_c_reaches_the_processes_tests_start():
    """A suite started in the background of a shell without job control (``nohup pytest &``)
    inherits SIGINT ignored, and so would every command it starts, which would then never see the
    Ctrl-C the interrupt tests send. A handler is reset to the default on exec; "ignored" is not."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield


@pytest.fixture
def lab() -> Iterator[Lab]:
    """Hosts for one test (Linux network namespaces), removed after it; a skip saying why without root."""
    lab = lab_or_skip()
    try:
        yield lab
    finally:
        lab.close()
