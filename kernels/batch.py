"""The batch axis of a search: the images' clouds and the clock that says which images take
part in the current generation.

Every search kernel reads its image's cloud from :class:`Images` and returns at once for an
image whose :class:`Clock` has run out (``generation[b] >= limit[b]``): images of one batch
may have different budgets or cloud sizes and so different numbers of generations, and an
image does exactly the work it would do searched alone.
"""

import warp as wp

__all__ = ["Images", "Clock", "active", "advance", "spread_steps"]


@wp.struct
class Images:
    """B point clouds, padded to the largest (N_max)."""

    points: wp.array2d[wp.vec3]  # (B, N_max) [m], padding repeats each cloud's first point
    n_points: wp.array[wp.int32]  # (B,) points of each cloud
    inv_sigma: wp.array[float]  # (B,) 1 / sigma of Eq. 1 [1/m]
    root_step: wp.array[float]  # (B,) scale of the root's hill-climbing steps [m]
    key: wp.array[wp.uint32]  # (B,) random stream of each image


@wp.struct
class Clock:
    """Generations done per image and the generation each image stops at."""

    generation: wp.array[wp.int32]  # (B,) generations done
    limit: wp.array[wp.int32]  # (B,) image b takes part while generation[b] < limit[b]


@wp.func
def active(clock: Clock, b: int) -> bool:
    return clock.generation[b] < clock.limit[b]


@wp.kernel
def advance(
    # Model:
    clock: Clock,  # its generation counts advance here, the one kernel that writes the clock
):
    """The end of a generation: every image that took part is one generation further."""
    b = wp.tid()
    if active(clock, b):
        clock.generation[b] = clock.generation[b] + 1


@wp.kernel
def spread_steps(
    # Model:
    clock: Clock,
    # Data in:
    per_thousand_in: wp.array[wp.int32],  # (B,) steps per 1000 generations
    # Data out:
    steps_out: wp.array[wp.int32],  # (B,) steps of the current generation
):
    """Steps spread evenly over the generations: generations 0..g-1 get g * rate // 1000 in
    all (integer arithmetic, the same on the host)."""
    b = wp.tid()
    g = wp.int64(clock.generation[b])
    r = wp.int64(per_thousand_in[b])
    steps_out[b] = wp.int32((g + wp.int64(1)) * r // wp.int64(1000) - g * r // wp.int64(1000))
