"""The pose record: a posed skeleton as result and truth files store it.

:class:`PoseRecord` is what an inferred pose (:class:`warpose.result.InferResult`) and a true
pose of a synthetic image (:class:`warpose.dataset.Truth`) have in common: the skeleton (its
name and full definition), the genome, and the posed capsules and joints that genome gives,
world frame, float64. Both build it the same way (:meth:`PoseRecord.fields_of`) and read their
skeleton back the same way (:meth:`PoseRecord.skeleton_object`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skeleton import Pose, Skeleton, skeleton_from_dict

__all__ = ["PoseRecord", "POSE_FIELDS"]

#: The fields of a pose record, in file order.
POSE_FIELDS = ("skeleton", "skeleton_def", "genome", "link_names", "link_origin", "link_rotation", "link_length",
               "link_radius", "joint_names", "joint_positions")


@dataclass(kw_only=True)
class PoseRecord:
    """One posed skeleton.

    Attributes:
        skeleton: the skeleton's name; ``skeleton_def`` its full description (file format).
        genome: (G,) root position [m], quaternion (x, y, z, w), link parameters in [0, 1].
        link_names: (L,) names, depth-first order.
        link_origin: (L, 3) each link's start (its joint) in the world [m].
        link_rotation: (L, 4) each link's world orientation (x, y, z, w); its axis is local +Z.
        link_length, link_radius: (L,) [m].
        joint_names, joint_positions: (L + 1,) names and (L + 1, 3) positions [m]: the root,
            then the far end of each link.
    """

    skeleton: str
    genome: np.ndarray
    link_names: list
    link_origin: np.ndarray
    link_rotation: np.ndarray
    link_length: np.ndarray
    link_radius: np.ndarray
    joint_names: list
    joint_positions: np.ndarray
    skeleton_def: dict = field(default_factory=dict, repr=False)

    @staticmethod
    def fields_of(skel: Skeleton, genome, *, name: str | None = None, pose: Pose | None = None) -> dict:
        """The record's fields for ``genome`` (G,) posed with ``skel`` (float64 forward
        kinematics); ``name``: the skeleton name to record (default ``skel.name``); ``pose``:
        ``skel.pose(genome)`` when computed already."""
        g = np.asarray(genome, dtype=np.float64)
        pose = skel.pose(g) if pose is None else pose
        return dict(skeleton=skel.name if name is None else name, skeleton_def=skel.to_dict(), genome=g,
                    link_names=skel.link_names, link_origin=pose.origin, link_rotation=pose.rotation,
                    link_length=pose.length, link_radius=pose.radius, joint_names=skel.joint_names,
                    joint_positions=pose.joints())

    @property
    def params(self) -> np.ndarray:
        """(G - 7,) the link parameters alone."""
        return self.genome[7:]

    @property
    def root_position(self) -> np.ndarray:
        return self.genome[0:3]

    @property
    def root_quaternion(self) -> np.ndarray:
        return self.genome[3:7]

    def skeleton_object(self) -> Skeleton:
        """The skeleton of ``skeleton_def``."""
        return skeleton_from_dict(self.skeleton_def, source=self.skeleton)

    def pose(self) -> Pose:
        """The genome posed again with the recorded skeleton."""
        return self.skeleton_object().pose(self.genome)
