"""gc_paused switches the cyclic collector off inside and restores its state after."""

import gc

import pytest

from aerotri.gc_pause import gc_paused


def test_restores_state_nested_and_on_error():
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()                 # the outer pause still holds
    assert gc.isenabled()
    with pytest.raises(ZeroDivisionError), gc_paused():
        raise ZeroDivisionError
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()                 # it was off before: stays off
    finally:
        gc.enable()


def test_as_decorator():
    @gc_paused()
    def f():
        return gc.isenabled()

    assert f() is False and f() is False and gc.isenabled()
