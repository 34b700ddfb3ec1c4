"""The parts of :mod:`warpose.skeleton`, one job a file: :mod:`.model` (links, the skeleton and its
float64 kinematics), :mod:`.format` (the file format and its validation), :mod:`.table` (the
degree-of-freedom table compiler, collision pairs, symmetries). Import the public names from
:mod:`warpose.skeleton`; the parts import nothing from it.
"""
