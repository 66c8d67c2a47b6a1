"""The one SIGTERM/SIGHUP handler of ``hil run``, ``hil sweep`` and ``hil tune``: what each
mode does with a signal, and that the old handlers come back."""

import os
import signal
import threading

import pytest

from hil.cli.signals import STOP_SIGNALS, stop_on_signals


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_with_an_event_a_signal_sets_it_and_is_recorded(sig):
    before = signal.getsignal(sig)
    stop = threading.Event()
    with stop_on_signals(stop) as received:
        os.kill(os.getpid(), sig)
        assert stop.wait(5.0)
        assert received == [sig]
    assert signal.getsignal(sig) is before


def test_without_an_event_the_first_signal_interrupts_once():
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as received:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            threading.Event().wait(5.0)
        # A second signal while the study is winding down is recorded, not raised again.
        os.kill(os.getpid(), signal.SIGTERM)
        threading.Event().wait(0.05)
        assert received == [signal.SIGTERM, signal.SIGTERM]
    assert signal.getsignal(signal.SIGTERM) is before


def test_outside_the_main_thread_nothing_is_installed():
    seen: list = []

    def body():
        with stop_on_signals(threading.Event()) as received:
            seen.append((received, signal.getsignal(signal.SIGTERM)))

    before = signal.getsignal(signal.SIGTERM)
    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [([], before)]
