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


SPAWN_KEYS = {"sensor": (17, 1), "actuator": (17, 2), "disturbance": (17, 3), "friction": (17, 4), "path": (22, 1)}
"""Spawn keys of the streams each feature draws from, children of the env generator's seed
sequence. Distinct from ``(0,)``, which the fuzzy controllers' run-time noise takes."""

KERNEL_STREAMS = ("sensor", "actuator", "disturbance")
"""The streams the compiled step draws from, as streams 1, 2, 3 (stream 0: the env's generator)."""


def spawn(rng: np.random.Generator, kind: str) -> np.random.Generator:
    """The generator of feature ``kind`` (:data:`SPAWN_KEYS`) for the episode seeded like ``rng``:
    the child of ``rng``'s seed sequence with that spawn key, so that it depends on the seed only,
    never on how many numbers ``rng`` or another stream has drawn."""
    seq = rng.bit_generator.seed_seq
    child = np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, *SPAWN_KEYS[kind]), pool_size=seq.pool_size)
    return np.random.Generator(type(rng.bit_generator)(child))


class Streams:
    """Every copy's random streams: the env's generator (stream 0) and the spawned streams of
    the features in ``kinds``; ``addresses`` (N, 4, 2) are the kernel's (stream ``j`` of
    :data:`KERNEL_STREAMS` at ``j + 1``; a stream no feature uses points at stream 0, never drawn).

    :meth:`update` respawns a copy's streams when its generator is replaced (a reset with a
    seed), and keeps them running otherwise, as the generator itself runs on across episodes.
    """

    def __init__(self, num_envs: int, kinds: tuple[str, ...]):
        self.kinds = kinds
        self.addresses = np.zeros((num_envs, 1 + len(KERNEL_STREAMS), 2), dtype=np.uint64)
        self.rngs: list[np.random.Generator | None] = [None] * num_envs
        self.spawned: list[dict[str, np.random.Generator]] = [{} for _ in range(num_envs)]
        self._source: Sequence[np.random.Generator] | None = None

    def __reduce__(self):
        """Copies and pickles keep the (copied) generators' states and rebuild the addresses."""
        return _restore_streams, (self.kinds, self.rngs, self.spawned)

    def _write(self, k: int) -> None:
        rng = self.rngs[k]
        own = [rng, *(self.spawned[k].get(kind, rng) for kind in KERNEL_STREAMS)]
        for j, g in enumerate(own):
            interface = g.bit_generator.ctypes
            self.addresses[k, j] = ctypes.cast(interface.next_double, ctypes.c_void_p).value, interface.state_address

    def update(self, rngs: Sequence[np.random.Generator]) -> None:
        """Follow ``rngs`` (one per copy): spawn the streams of every copy whose generator changed."""
        for k, rng in enumerate(rngs):
            if rng is not self.rngs[k]:
                self.rngs[k] = rng
                self.spawned[k] = {kind: spawn(rng, kind) for kind in self.kinds}
                self._write(k)
        self._source = rngs

    def same(self, rngs: Sequence[np.random.Generator]) -> bool:
        """Whether ``rngs`` are exactly the followed generators (identity, in order)."""
        return rngs is self._source or all(a is b for a, b in zip(rngs, self.rngs, strict=True))

    def stream(self, k: int, kind: str) -> np.random.Generator:
        """Copy ``k``'s generator of feature ``kind``."""
        return self.spawned[k][kind]


def _restore_streams(kinds, rngs, spawned) -> Streams:
    streams = Streams(len(rngs), kinds)
    streams.rngs, streams.spawned = list(rngs), [dict(s) for s in spawned]
    for k, rng in enumerate(rngs):
        if rng is not None:
            streams._write(k)
    return streams
