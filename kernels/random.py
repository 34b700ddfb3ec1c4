"""Counter-based random numbers for the device-resident search.

Every random number of a search is a pure function of a key and a counter: no state is
carried from one draw to the next, so a thread can draw any number of its stream in any
order, a replayed CUDA graph needs nothing new from the host, and the numbers an image gets
do not depend on the batch it was searched in. Keys are 32-bit hashes chained over the
search's seed, the image's key, the purpose of the draw (see the ``PURPOSE_*`` constants),
the generation and the individual (:func:`key_of`). The hash is Chris Wellons' "lowbias32"
integer mixer; :mod:`warpose.search.streams` holds the float64 NumPy twin used on the host
and in the tests.
"""

import warp as wp

__all__ = [
    "mix",
    "key_of",
    "uniform",
    "normal",
    "below",
    "permute",
    "PURPOSE_INIT",
    "PURPOSE_OFFSPRING",
    "PURPOSE_MUTATION",
    "PURPOSE_IMMIGRANT",
    "PURPOSE_CLIMB",
    "PURPOSE_PREDICTOR",
    "PURPOSE_RANDOM_PREDICTOR",
    "PURPOSE_REFINE",
    "PURPOSE_ARBITRATE",
    "PURPOSE_LOCAL",
    "PERMUTE_STREAM",
]

# What a stream is for (the second link of every key chain).
PURPOSE_INIT = wp.constant(1)
PURPOSE_OFFSPRING = wp.constant(2)
PURPOSE_MUTATION = wp.constant(3)
PURPOSE_IMMIGRANT = wp.constant(4)
PURPOSE_CLIMB = wp.constant(5)
PURPOSE_PREDICTOR = wp.constant(6)
PURPOSE_RANDOM_PREDICTOR = wp.constant(7)
PURPOSE_REFINE = wp.constant(8)
PURPOSE_ARBITRATE = wp.constant(9)
PURPOSE_LOCAL = wp.constant(10)

# Counters below this are for named draws (a node, a scale); per-slot normals start here.
SLOT_COUNTER = wp.constant(16)

# Sub-stream of a key reserved for the Feistel rounds of :func:`permute` (2**30): the rounds
# draw from stream ``key_of(key, PERMUTE_STREAM)``, apart from the sub-streams 0, 1, 2, ... a
# caller keys its pairs and children on.
PERMUTE_STREAM = wp.constant(1 << 30)

# lowbias32's multipliers and the golden-ratio increment, typed so the C++ holds them unsigned
_M1 = wp.constant(wp.uint32(0x7FEB352D))
_M2 = wp.constant(wp.uint32(0x846CA68B))
_GOLDEN = wp.constant(wp.uint32(0x9E3779B9))
_OFFSET = wp.constant(wp.uint32(0x632BE5AB))


@wp.func
def mix(h: wp.uint32) -> wp.uint32:
    """A 32-bit integer hash with full avalanche ("lowbias32")."""
    h = h ^ (h >> wp.uint32(16))
    h = h * _M1
    h = h ^ (h >> wp.uint32(15))
    h = h * _M2
    h = h ^ (h >> wp.uint32(16))
    return h


@wp.func
def key_of(key: wp.uint32, x: int) -> wp.uint32:
    """The key of sub-stream ``x`` of stream ``key`` (x >= 0)."""
    return mix(key ^ mix(wp.uint32(x) * _GOLDEN + _OFFSET))


@wp.func
def uniform(key: wp.uint32, j: int) -> float:
    """Draw ``j`` of stream ``key``: uniform in [0, 1), 24 random bits."""
    return float(key_of(key, j) >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def normal(key: wp.uint32, j: int) -> float:
    """Draw ``j`` of stream ``key``: a standard normal (Box-Muller on counters 2j + 16, 2j + 17)."""
    u1 = (float(key_of(key, 2 * j + SLOT_COUNTER) >> wp.uint32(8)) + 1.0) * (1.0 / 16777217.0)
    u2 = uniform(key, 2 * j + SLOT_COUNTER + 1)
    return wp.sqrt(-2.0 * wp.log(u1)) * wp.cos(6.283185307179586 * u2)


@wp.func
def below(key: wp.uint32, j: int, n: int) -> int:
    """Draw ``j`` of stream ``key``: an integer uniform in [0, n) (n >= 1)."""
    return wp.min(int(uniform(key, j) * float(n)), n - 1)


@wp.func
def permute(i: int, n: int, half_bits: int, key: wp.uint32) -> int:
    """A pseudo-random permutation of [0, n) evaluated at i: a 4-round Feistel network on
    2 * half_bits bits (4**half_bits >= n), cycle-walked back into [0, n). Every thread of a
    launch can find its own partner without a shuffle or a sort. The round function draws
    from sub-stream :data:`PERMUTE_STREAM` of ``key``, so the pairing shares no draw with the
    caller's sub-streams of ``key``."""
    mask = (1 << half_bits) - 1
    kp = key_of(key, PERMUTE_STREAM)
    x = int(i)
    done = bool(False)
    while not done:
        left = x >> half_bits
        right = x & mask
        for r in range(4):
            f = int(key_of(kp, right * 4 + r) & wp.uint32(mask))
            t = left ^ f
            left = right
            right = t
        x = (left << half_bits) | right
        done = x < n
    return x
