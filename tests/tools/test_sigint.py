"""Ctrl-C in a lockstep run ends it between two control periods, where the CLI turns it into one line and 130:
raised inside a callback from C (numpy asking CasADi's DM.__array__) it had come out as a SystemError."""

import os
import signal

import pytest

from mavfleet.tools.formation_run import sigint_between_ticks


def test_sigint_waits_for_the_check_and_a_second_one_does_not() -> None:
    with sigint_between_ticks() as check:
        check()  # nothing pending
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(10_000))  # Python runs on: the signal is only noted
        with pytest.raises(KeyboardInterrupt):
            check()
    with sigint_between_ticks() as check:
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C: at once, for a run that no longer ticks
            sum(range(10_000))


def test_the_handler_is_given_back() -> None:
    before = signal.getsignal(signal.SIGINT)
    with sigint_between_ticks():
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before
