"""Kernels handed to the compiled marchers as FunctionPointers (fsurf.kernels.signatures.pointer): the address
numba's own conversion of the dispatcher finds, so a call computes exactly what it computes with the dispatcher."""

import numpy as np
from numba import njit, types
from numba.experimental.function_type import _get_wrapper_address

from fsurf.kernels.signatures import FunctionPointer, pointer, surface_type
from fsurf.kernels.surface import compile_surface
from fsurf.scene import scene_from_text


@njit(types.UniTuple(types.float64, 4)(surface_type, types.float64, types.float64[::1]))
def _call(surface, x, p):
    return surface(x, 0.5 * x, -x, p)


def _kernel():
    eq = scene_from_text("sin(x) sin(y) sin(z) + x^2 = 0.1").equation
    return compile_surface(eq.expr, eq.parameters, eq.text)


def test_a_pointer_holds_the_address_numba_s_conversion_finds():
    kernel = _kernel()
    made = pointer(kernel.surface, surface_type)
    assert isinstance(made, FunctionPointer) and made._numba_type_ == surface_type
    assert made.__wrapper_address__() == _get_wrapper_address(kernel.surface, surface_type.signature)


def test_a_call_through_the_pointer_equals_the_call_through_the_dispatcher():
    kernel = _kernel()
    p = kernel.parameter_array({})
    made = pointer(kernel.surface, surface_type)
    for x in np.linspace(-3.0, 3.0, 13):
        assert _call(made, x, p) == _call(kernel.surface, x, p) == kernel.surface(x, 0.5 * x, -x, p)


def test_none_and_what_cannot_be_addressed_pass_through():
    assert pointer(None, surface_type) is None

    @njit
    def not_compiled(x, y, z, p):
        return x, y, z, p[0]

    assert pointer(not_compiled, surface_type) is not_compiled  # no overload of that signature: numba converts it
