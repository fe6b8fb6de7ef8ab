"""Kinematic models: turn matcher targets into commands a robot's body can really perform (docs/ALGORITHMS.md §2)."""

from __future__ import annotations

from .diff_drive import DiffDriveModel, PlanarTarget
from .profiles import DiffDriveProfile, JointProfile, ProfileError, SpineProfile, load_profile
from .spine import JointsCommand, JointsTarget, SpineModel

__all__ = [
    "DiffDriveModel",
    "DiffDriveProfile",
    "JointProfile",
    "JointsCommand",
    "JointsTarget",
    "PlanarTarget",
    "ProfileError",
    "SpineModel",
    "SpineProfile",
    "load_profile",
]
