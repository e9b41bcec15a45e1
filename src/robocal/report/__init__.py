"""Metrics, statistics, tables, atomic writers and figures."""

from .io import check_writable_dir, check_writable_file, remove_empty_dirs, save_figure_atomic, to_jsonable, write_json_atomic, write_text_atomic
from .metrics import error_stats, fold_stats, landing_stats, per_axis_stats, percent_reduction, rmse
from .stats import signed_rank_sums, wilcoxon
from .tables import markdown_table

__all__ = [
    "error_stats",
    "landing_stats",
    "fold_stats",
    "per_axis_stats",
    "percent_reduction",
    "rmse",
    "wilcoxon",
    "signed_rank_sums",
    "markdown_table",
    "write_json_atomic",
    "write_text_atomic",
    "save_figure_atomic",
    "to_jsonable",
    "check_writable_dir",
    "check_writable_file",
    "remove_empty_dirs",
]
