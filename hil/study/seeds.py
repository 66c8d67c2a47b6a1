"""Every case's seed and parameters from one root seed, whatever runs it and in what order.

Draw ``j`` of a study is ``SeedSequence(root_seed).spawn(n)[j]`` for any ``n > j`` (built here
directly as ``SeedSequence(root_seed, spawn_key=(j,))``). Its first child seeds the load cell's
noise; its second gives each parameter a stream of its own, keyed by the parameter's name, so
adding a distribution to a study leaves the other parameters' draws as they were. A draw depends
on nothing but ``(root_seed, j)`` and the distributions: not on the number of workers, the
backend, or the order cases finish in.

A study runs draw ``j`` at every (controller, deadband) it compares: common random numbers, so
a difference between two deadbands is the deadband's and not the luck of the draw.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from hil.study.uncertainty import Uncertainty

#: The largest root seed (numpy takes any non-negative integer; this keeps it printable).
MAX_ROOT_SEED = 2**63 - 1


@dataclass(frozen=True)
class Draw:
    """One sample of the uncertainty: the noise seed and the parameters of draw ``index``."""

    index: int
    seed: int
    parameters: dict[str, float] = field(default_factory=dict)


def draw_sequence(root_seed: int, index: int) -> np.random.SeedSequence:
    """Draw ``index``'s seed sequence: the ``index``-th child of the root's ``spawn``."""
    return np.random.SeedSequence(root_seed, spawn_key=(index,))


def _name_key(name: str) -> int:
    return zlib.crc32(name.encode())


def draw(uncertainty: Uncertainty, root_seed: int, index: int) -> Draw:
    """Draw ``index`` of a study with ``root_seed``."""
    if not 0 <= root_seed <= MAX_ROOT_SEED:
        raise ValueError(f"root seed {root_seed} outside 0..{MAX_ROOT_SEED}")
    if index < 0:
        raise ValueError(f"draw index {index} < 0")
    noise, params = draw_sequence(root_seed, index).spawn(2)
    # A 32-bit seed: what `hil run --seed N` takes, printed in a failing case's command line.
    seed = int(noise.generate_state(1, np.uint32)[0])
    parameters = {}
    for name, dist in uncertainty.distributions:
        stream = np.random.SeedSequence(params.entropy, spawn_key=(*params.spawn_key,
                                                                    _name_key(name)))
        parameters[name] = float(dist.sample(np.random.default_rng(stream)))
    return Draw(index, seed, parameters)


def draws(uncertainty: Uncertainty, root_seed: int, indices: Iterable[int]) -> list[Draw]:
    """:func:`draw` for each of ``indices``."""
    return [draw(uncertainty, root_seed, j) for j in indices]
