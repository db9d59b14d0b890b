"""Evaluation with the paper's metrics and figures: the network on fixed test sets, refinement and rig calibration."""

from kcalib.eval.check import CheckMove, CheckReport, evaluate_check, format_check_table
from kcalib.eval.evaluate import EvalReport, evaluate, format_table, save_report
from kcalib.eval.figures import (
    depth_overlay,
    edge_masks,
    paint_dots,
    plot_edge_check,
    plot_error_histograms,
    plot_error_vs_miscalibration,
    plot_landscape,
    plot_overlays,
    pose_error_title,
)
from kcalib.eval.metrics import SUCCESS_THRESHOLDS, concat_errors, rate_interval, summarize_errors
from kcalib.eval.refinement import (
    RefineReport,
    evaluate_refinement,
    evaluate_rig,
    format_refine_table,
    group_by_calibration,
    miss_cause,
    winner_kind,
)
from kcalib.eval.sensitivity import pose_sensitivity

__all__ = [
    "CheckMove",
    "CheckReport",
    "EvalReport",
    "RefineReport",
    "SUCCESS_THRESHOLDS",
    "concat_errors",
    "depth_overlay",
    "edge_masks",
    "evaluate",
    "evaluate_check",
    "evaluate_refinement",
    "evaluate_rig",
    "format_check_table",
    "format_refine_table",
    "format_table",
    "group_by_calibration",
    "miss_cause",
    "paint_dots",
    "plot_edge_check",
    "plot_error_histograms",
    "plot_error_vs_miscalibration",
    "plot_landscape",
    "plot_overlays",
    "pose_error_title",
    "pose_sensitivity",
    "rate_interval",
    "save_report",
    "summarize_errors",
    "winner_kind",
]
