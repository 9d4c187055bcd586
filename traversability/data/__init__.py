"""The data stage: trials -> strips -> dataset.

Plan a world's trials (:mod:`.plan`), run them in pybullet (:mod:`.trials`) as a resumable
sharded collection (:mod:`.shards`, :mod:`.collection`) of :class:`TrialSet` records
(:mod:`.trialset`, files :mod:`.trialset_io`), measure how repeatable their labels are
(:mod:`.repeat`), cut every trial's strip from any height map (:mod:`.geometry`,
:mod:`.strips`) into a :class:`StripDataset` (:mod:`.dataset`, files :mod:`.dataset_io`) and
normalise it for the models (:mod:`.normalize`); :mod:`.synthetic` draws labelled strips
without physics. The commands are :mod:`.cli` (``locmap collect``, ``strips``, ``repeat``).

Every public name is re-exported here and imported on first use, so that importing this
package stays cheap (pybullet, h5py, scipy and torch load only when a name needs them).
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS = {
    "CELL_SIZE_M": "plan",
    "MAX_JITTER_XY_M": "plan",
    "MAX_JITTER_YAW_DEG": "plan",
    "N_HEADINGS": "plan",
    "TrialSpec": "plan",
    "headings_for_world": "plan",
    "jitter_specs": "plan",
    "plan_grid": "plan",
    "plan_trials": "plan",
    "specs_to_arrays": "plan",
    "trial_seed": "plan",
    "BLOCKED_PROGRESS_M": "trials",
    "DROP_HEIGHTS_M": "trials",
    "TrialParams": "trials",
    "TrialRunner": "trials",
    "run_trial": "trials",
    "ODOMETRY_COLUMNS": "trialset",
    "TrialResult": "trialset",
    "TrialSet": "trialset",
    "read_trialset": "trialset_io",
    "write_trialset": "trialset_io",
    "CollectionStatus": "shards",
    "MANIFEST_NAME": "shards",
    "MERGED_NAME": "shards",
    "collect_trials": "shards",
    "inspect_collection": "shards",
    "collect_world": "collection",
    "plan_world": "collection",
    "trials_world": "collection",
    "world_record": "collection",
    "strips_from_trials": "collection",
    "bayes_accuracy_bounds": "repeat",
    "label_repeatability": "repeat",
    "repeat_trials": "repeat",
    "repeatability_of": "repeat",
    "BACK_EDGE_M": "geometry",
    "END_FOOTPRINT": "geometry",
    "FRONT_EDGE_M": "geometry",
    "ROBOT_LENGTH_M": "geometry",
    "ROBOT_WIDTH_M": "geometry",
    "START_FOOTPRINT": "geometry",
    "STRIP_COLS": "geometry",
    "STRIP_LENGTH_M": "geometry",
    "STRIP_RESOLUTION": "geometry",
    "STRIP_ROWS": "geometry",
    "STRIP_WIDTH_M": "geometry",
    "count_unknown": "geometry",
    "strip_cell_centers": "geometry",
    "strip_cell_of": "geometry",
    "strip_corners": "geometry",
    "CT_MARGIN_CELLS": "strips",
    "METHODS": "strips",
    "cut_strip": "strips",
    "cut_strips": "strips",
    "BACK_MARGIN_M": "dataset",
    "DRIVE_DISTANCE_M": "dataset",
    "FAIL_TYPES": "dataset",
    "FORMAT_VERSION": "dataset",
    "FRONT_MARGIN_M": "dataset",
    "RESOLUTION": "dataset",
    "ROVER_LENGTH_M": "dataset",
    "ROVER_WIDTH_M": "dataset",
    "STRIP_SHAPE": "dataset",
    "StripDataset": "dataset",
    "TRACK_WIDTH_M": "dataset",
    "plot_time_histogram": "dataset",
    "region_split": "dataset",
    "stratified_split": "dataset",
    "read_strip_dataset": "dataset_io",
    "read_strip_labels": "dataset_io",
    "read_strip_rows": "dataset_io",
    "write_strip_dataset": "dataset_io",
    "START_WINDOW": "normalize",
    "StripTorchDataset": "normalize",
    "normalize_strips": "normalize",
    "normalize_variance": "normalize",
    "start_heights": "normalize",
    "SyntheticParams": "synthetic",
    "label_strips": "synthetic",
    "make_separable_strips": "synthetic",
    "make_synthetic_strips": "synthetic",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
