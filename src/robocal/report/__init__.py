"""Metrics, statistics, tables, atomic writers and figures."""

from .._lazy import lazy_exports

# iso9283 (the function) shares its submodule's name: imported here, so a later import of
# the submodule cannot replace the package's attribute with the module
from .iso9283 import iso9283

#: submodule -> the public names it defines, imported on first use (robocal._lazy, issue 27)
_EXPORTS = {
    "html": [
        "markdown_to_html", "report_kind", "write_calibration_report", "write_compensator_report",
        "write_experiment_report", "write_report",
    ],
    "io": [
        "check_writable_dir", "check_writable_file", "remove_empty_dirs", "save_figure_atomic", "to_jsonable",
        "write_json_atomic", "write_text_atomic",
    ],
    "outdir": [
        "MANIFEST_NAME", "OutputRun", "add_to_manifest", "prepare_output_dir", "read_manifest", "run_files",
        "written_by_run",
    ],
    "iso9283": ["ISO9283_STANDARD", "iso9283_distance"],
    "metrics": [
        "error_stats", "fold_stats", "landing_stats", "orientation_fold_stats", "orientation_stats",
        "per_axis_stats", "percent_reduction", "rmse", "wrap_angle_deg",
    ],
    "progress": ["progress_bar", "progress_enabled", "set_quiet", "track"],
    "stats": ["signed_rank_sums", "wilcoxon"],
    "tables": ["markdown_table"],
}

__all__ = [
    "error_stats", "landing_stats", "fold_stats", "orientation_stats", "orientation_fold_stats",
    "wrap_angle_deg", "progress_bar", "progress_enabled", "set_quiet", "track", "per_axis_stats",
    "percent_reduction", "rmse", "iso9283", "iso9283_distance", "ISO9283_STANDARD", "wilcoxon",
    "signed_rank_sums", "markdown_table", "write_calibration_report", "write_compensator_report",
    "write_experiment_report", "write_report", "report_kind", "markdown_to_html", "write_json_atomic",
    "write_text_atomic", "save_figure_atomic", "to_jsonable", "check_writable_dir", "check_writable_file",
    "remove_empty_dirs", "MANIFEST_NAME", "OutputRun", "prepare_output_dir", "read_manifest", "run_files",
    "written_by_run", "add_to_manifest",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
