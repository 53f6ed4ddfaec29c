"""Shared test helpers."""

import signal

import pytest


@pytest.fixture(autouse=True, scope="session")
def _ctrl_c_reaches_the_processes_tests_start():
    """A suite started in the background of a shell without job control (``nohup pytest &``)
    inherits SIGINT ignored, and so would every command it starts, which would then never see the
    Ctrl-C the interrupt tests send. A handler is reset to the default on exec; "ignored" is not."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
