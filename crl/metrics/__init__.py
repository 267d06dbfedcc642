"""Stereo metrics (EPE, bad-tau / 3PE, KITTI D1), pooling, evaluation loop and maps."""

from crl.metrics.accumulator import ErrorCounts, MetricAccumulator, count_errors
from crl.metrics.errors import bad_pixel_rate, d1_error, d1_outliers, end_point_error, valid_mask
from crl.metrics.evaluation import evaluate
from crl.metrics.report import format_table
from crl.metrics.visualize import colourise_disparity, colourise_error

__all__ = [
    "ErrorCounts",
    "MetricAccumulator",
    "bad_pixel_rate",
    "colourise_disparity",
    "colourise_error",
    "count_errors",
    "d1_error",
    "d1_outliers",
    "end_point_error",
    "evaluate",
    "format_table",
    "valid_mask",
]
