"""numba's load on a thread of its own while a bake starts (base.compiled.kernels_loading)."""

import threading

import pytest

from thermal_twin.thermal_addon.base import compiled
from thermal_twin.thermal_addon.base.errors import InputError


def _loaders():
    return [t for t in threading.enumerate() if t.name == "numba load"]


def test_the_kernels_are_loaded_by_the_thread_and_it_is_gone_after():
    compiled.compiled_kernels.cache_clear()
    with compiled.kernels_loading():
        pass  # the block itself never asks for the kernels
    assert compiled.compiled_kernels.cache_info().currsize == 1  # the thread's call is what filled it
    assert compiled.compiled_kernels() is not None and compiled.compiled_kernels().probe is not None
    assert not _loaders()


def test_a_failing_block_raises_its_own_error_and_leaves_no_thread():
    compiled.compiled_kernels.cache_clear()
    with pytest.raises(InputError, match="the survey's own problem"):
        with compiled.kernels_loading():
            raise InputError("the survey's own problem")
    assert not _loaders()
    assert compiled.compiled_kernels.cache_info().currsize == 1
