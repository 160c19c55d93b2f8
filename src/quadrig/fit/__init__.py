"""Fitting the skeleton to a mesh, and its evaluation."""

from .auto import AutoConstants, AutoTargets, calibrate_constants, estimate_targets, fit_auto, measure_constants
from .errors import JointErrors, joint_errors
from .landmarks import FitResult, fit_landmarks, landmarks_from_json, load_landmarks
from .orient import Orientation, detect_orientation
from .report import render_views, truth_table, write_report

__all__ = [
    "AutoConstants", "AutoTargets", "FitResult", "JointErrors", "Orientation", "calibrate_constants",
    "detect_orientation", "estimate_targets", "fit_auto", "fit_landmarks", "joint_errors", "landmarks_from_json",
    "load_landmarks", "measure_constants", "render_views", "truth_table", "write_report",
]
