"""NumPy random generators drawn from compiled code, one generator per copy.

NumPy documents a ctypes interface for every bit generator (``BitGenerator.ctypes``:
the address of its state and a ``next_double`` function pointer) for use from numba
(NumPy's "Extending via Numba"). :func:`next_double` calls that pointer, so a kernel
can draw from N generators in one call, consuming each exactly as
``Generator.random()`` would: the streams stay bit-identical to NumPy's, and a copy of
a batch replays a single env with the same seed.

The addresses are valid while the generators live: :class:`Generators` holds them, and
a copied or unpickled :class:`Generators` takes the addresses of its own copies.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def next_double(typingctx, function, state):
    """``function(state)``: a bit generator's ``next_double`` given both addresses (uint64)."""
    signature = types.float64(types.uint64, types.uint64)

    def codegen(context, builder, sig, args):
        void_p = ir.IntType(8).as_pointer()
        fn = builder.inttoptr(args[0], ir.FunctionType(ir.DoubleType(), [void_p]).as_pointer())
        return builder.call(fn, [builder.inttoptr(args[1], void_p)])

    return signature, codegen


class Generators:
    """The generators of a batch and their ``(next_double, state)`` addresses, (N, 2) uint64.

    Args:
        generators: one ``numpy.random.Generator`` per copy (kept alive here).
    """

    def __init__(self, generators: Sequence[np.random.Generator]):
        self._source = generators
        self.generators = tuple(generators)
        self.addresses = np.empty((len(self.generators), 2), dtype=np.uint64)
        for k, rng in enumerate(self.generators):
            interface = rng.bit_generator.ctypes
            self.addresses[k] = ctypes.cast(interface.next_double, ctypes.c_void_p).value, interface.state_address

    def __reduce__(self):
        """Copies and pickles rebuild the addresses from the (copied) generators."""
        return Generators, (self._source,)

    def same(self, generators: Sequence[np.random.Generator]) -> bool:
        """Whether ``generators`` are exactly the held ones (identity, in order)."""
        return generators is self._source or (len(generators) == len(self.generators) and all(
            a is b for a, b in zip(generators, self.generators, strict=True)))
