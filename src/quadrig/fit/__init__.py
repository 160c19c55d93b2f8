"""Fitting the skeleton to a mesh, and its evaluation."""

from .errors import JointErrors, joint_errors

__all__ = ["JointErrors", "joint_errors"]
