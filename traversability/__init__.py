"""Traversability: strip datasets, CNNs and rule-based baselines, training and reports.

Every public name is re-exported here but imported lazily (on first use), so that importing
the package, or its CLI provider :mod:`traversability.cli`, stays cheap: torch, timm,
scikit-learn and h5py load only when a name that needs them is used.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "traversability.dataset": [
        "BACK_MARGIN_M",
        "DRIVE_DISTANCE_M",
        "FAIL_TYPES",
        "FORMAT_VERSION",
        "FRONT_MARGIN_M",
        "RESOLUTION",
        "ROVER_LENGTH_M",
        "ROVER_WIDTH_M",
        "START_WINDOW",
        "STRIP_SHAPE",
        "StripDataset",
        "StripTorchDataset",
        "TRACK_WIDTH_M",
        "normalize_strips",
        "normalize_variance",
        "plot_time_histogram",
        "read_strip_dataset",
        "region_split",
        "start_heights",
        "stratified_split",
        "write_strip_dataset",
    ],
    "traversability.synthetic": [
        "SyntheticParams",
        "label_strips",
        "make_separable_strips",
        "make_synthetic_strips",
    ],
    "traversability.baselines": [
        "BASELINES",
        "LinearCalibration",
        "RoughnessParams",
        "ThresholdClassifier",
        "UPDClassifier",
        "UPDRegressor",
        "baseline_features",
        "fit_linear_calibration",
        "height_feature",
        "local_terrain",
        "make_baseline",
        "roughness_indicator",
        "run_baselines",
        "upd_features",
    ],
    "traversability.plan": [
        "CELL_SIZE_M",
        "N_HEADINGS",
        "TrialSpec",
        "headings_for_world",
        "jitter_specs",
        "plan_grid",
        "plan_trials",
        "specs_to_arrays",
        "trial_seed",
    ],
    "traversability.strips": [
        "BACK_EDGE_M",
        "FRONT_EDGE_M",
        "METHODS",
        "ROBOT_LENGTH_M",
        "ROBOT_WIDTH_M",
        "STRIP_COLS",
        "STRIP_LENGTH_M",
        "STRIP_RESOLUTION",
        "STRIP_ROWS",
        "STRIP_WIDTH_M",
        "CT_MARGIN_CELLS",
        "END_FOOTPRINT",
        "START_FOOTPRINT",
        "count_unknown",
        "cut_strip",
        "cut_strips",
        "strip_cell_centers",
        "strip_cell_of",
        "strip_corners",
    ],
    "traversability.trialset": [
        "MANIFEST_NAME",
        "MERGED_NAME",
        "ODOMETRY_COLUMNS",
        "CollectionStatus",
        "TrialResult",
        "TrialSet",
        "collect_trials",
        "inspect_collection",
        "read_trialset",
        "write_trialset",
    ],
    "traversability.collect": [
        "DROP_HEIGHTS_M",
        "TrialParams",
        "TrialRunner",
        "collect_world",
        "plan_world",
        "run_trial",
        "strips_from_trials",
    ],
    "traversability.models": [
        "CompactBackbone",
        "DEFAULT_MODEL",
        "HEADS",
        "TraversabilityNet",
        "available_models",
        "checkpoint_build_kwargs",
        "count_flops",
        "count_params",
        "create_model",
        "load_weights",
        "model_build_kwargs",
        "optimize_for_inference",
        "register_model",
    ],
    "traversability.train": [
        "CHECKPOINT_FORMAT",
        "TrainConfig",
        "TrainResult",
        "dataset_fingerprint",
        "evaluate",
        "load_checkpoint",
        "load_trained_model",
        "predict",
        "save_checkpoint",
        "train_model",
    ],
    "traversability.repeatability": [
        "bayes_accuracy_bounds",
        "label_repeatability",
        "repeat_trials",
        "repeatability_of",
    ],
    "traversability.report": [
        "classification_metrics",
        "format_markdown",
        "jsonable",
        "merge_rows",
        "plot_accuracy_bars",
        "plot_confusion",
        "plot_rmse_bars",
        "regression_metrics",
        "time_inference",
        "write_report",
    ],
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'traversability' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
