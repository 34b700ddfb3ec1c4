"""The NumPy twin of :mod:`kernels.random`: the same counter-based streams on the host, for
the images' stream keys and for the tests that check the device draws."""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["mix", "key_of", "uniform", "normal", "below", "permute", "permute_key", "PERMUTE_STREAM", "half_bits",
           "image_keys", "cloud_stream"]

_U32 = np.uint32


def mix(h) -> np.ndarray:
    """lowbias32, elementwise on uint32 (wrapping arithmetic)."""
    h = np.asarray(h, dtype=np.uint64) & 0xFFFFFFFF
    h ^= h >> 16
    h = (h * 0x7FEB352D) & 0xFFFFFFFF
    h ^= h >> 15
    h = (h * 0x846CA68B) & 0xFFFFFFFF
    h ^= h >> 16
    return h.astype(_U32)


def key_of(key, x) -> np.ndarray:
    x = (np.asarray(x, dtype=np.uint64) * 0x9E3779B9 + 0x632BE5AB) & 0xFFFFFFFF
    return mix(np.asarray(key, dtype=np.uint64) ^ mix(x).astype(np.uint64))


def uniform(key, j) -> np.ndarray:
    """Uniform in [0, 1) (exact in float32, as on the device)."""
    return (key_of(key, j) >> _U32(8)).astype(np.float64) / 16777216.0


def normal(key, j) -> np.ndarray:
    j = np.asarray(j, dtype=np.int64)
    u1 = ((key_of(key, 2 * j + 16) >> _U32(8)).astype(np.float64) + 1.0) / 16777217.0
    u2 = uniform(key, 2 * j + 17)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def below(key, j, n) -> np.ndarray:
    """Integer uniform in [0, n): the product rounded in float32 as the device rounds it."""
    u = uniform(key, j).astype(np.float32) * np.asarray(n, dtype=np.float32)
    return np.minimum(u.astype(np.int64), np.asarray(n) - 1)


def half_bits(n: int) -> int:
    """The smallest h with 4**h >= n (the Feistel network's half width)."""
    h = 0
    while 4**h < n:
        h += 1
    return h


PERMUTE_STREAM = 1 << 30  # the sub-stream of a key the Feistel rounds draw from (kernels.random)


def permute_key(key) -> np.ndarray:
    """The key of the Feistel rounds of :func:`permute` under ``key``: its sub-stream
    :data:`PERMUTE_STREAM`."""
    return key_of(key, PERMUTE_STREAM)


def permute(i: int, n: int, key: int) -> int:
    """The Feistel permutation of [0, n) of :func:`kernels.random.permute` at i."""
    h = half_bits(n)
    mask = (1 << h) - 1
    kp = permute_key(key)
    x = int(i)
    while True:
        left, right = x >> h, x & mask
        for r in range(4):
            f = int(key_of(kp, right * 4 + r)) & mask
            left, right = right, left ^ f
        x = (left << h) | right
        if x < n:
            return x


def cloud_stream(points) -> int:
    """The default stream number of a cloud: a CRC-32 of its points as float32 (what the
    device holds), so that an image's draws depend on the image itself and the seed, not on
    its place in a batch, and two different images of a batch draw independently."""
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float32))
    return zlib.crc32(p.tobytes()) & 0x7FFFFFFF


def image_keys(seed: int, streams) -> np.ndarray:
    """The random stream key (uint32) of each image: a hash of the search's seed and the
    image's stream number (by default :func:`cloud_stream` of its cloud). Images with the same
    stream number draw the same numbers, which is what makes a result independent of the
    batch it was searched in."""
    s = np.asarray(streams, dtype=np.uint64)
    base = key_of(mix(np.uint64(int(seed) & 0xFFFFFFFF) ^ np.uint64(0x5EED5EED)), 0)
    return key_of(base, s).astype(_U32)
