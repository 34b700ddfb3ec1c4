"""Warp device code of warpose (installed as ``warpose.kernels``).

One domain a file: :mod:`geometry` (capsule and segment distances, ray-capsule),
:mod:`kinematics` (parameters to link capsules for a whole population), :mod:`fitness`
(Eq. 1 for all population x predictor pairs, full-cloud fitness, collision count),
:mod:`search` (parallel hill-climbing), :mod:`raycast` (synthetic depth).
This package imports nothing from warpose's host side.
"""
