"""The learning stage: models and baselines, fitted and scored on strip datasets.

CNNs (:mod:`.models`, a registry of backbones) trained (:mod:`.train`, files
:mod:`.checkpoints`) and scored (:mod:`.scoring`); the thesis' rule-based and shallow
baselines (:mod:`.baselines` on the features of :mod:`.features`); scores, figures
and tables (:mod:`.report`). The commands are :mod:`.cli` (``locmap train``, ``baselines``).

Every public name is re-exported here and imported on first use, so that importing this
package stays cheap (torch, timm and scikit-learn load only when a name needs them).
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS = {
    "CompactBackbone": "models",
    "DEFAULT_MODEL": "models",
    "HEADS": "models",
    "MODEL_REGISTRY": "models",
    "TraversabilityNet": "models",
    "available_models": "models",
    "checkpoint_build_kwargs": "models",
    "count_flops": "models",
    "count_params": "models",
    "create_model": "models",
    "model_build_kwargs": "models",
    "optimize_for_inference": "models",
    "register_model": "models",
    "CHECKPOINT_FORMAT": "checkpoints",
    "load_checkpoint": "checkpoints",
    "load_trained_model": "checkpoints",
    "load_weights": "checkpoints",
    "save_checkpoint": "checkpoints",
    "TrainConfig": "train",
    "TrainResult": "train",
    "dataset_fingerprint": "train",
    "train_model": "train",
    "evaluate": "scoring",
    "predict": "scoring",
    "BASELINES": "baselines",
    "BASELINE_REGISTRY": "baselines",
    "BaselineSpec": "baselines",
    "LinearCalibration": "baselines",
    "ThresholdClassifier": "baselines",
    "UPDClassifier": "baselines",
    "UPDRegressor": "baselines",
    "available_baselines": "baselines",
    "baseline_features": "baselines",
    "fit_linear_calibration": "baselines",
    "make_baseline": "baselines",
    "register_baseline": "baselines",
    "run_baselines": "baselines",
    "RoughnessParams": "features",
    "height_feature": "features",
    "local_terrain": "features",
    "roughness_indicator": "features",
    "upd_features": "features",
    "classification_metrics": "report",
    "format_markdown": "report",
    "jsonable": "report",
    "merge_rows": "report",
    "plot_accuracy_bars": "report",
    "plot_confusion": "report",
    "plot_rmse_bars": "report",
    "regression_metrics": "report",
    "time_inference": "report",
    "write_report": "report",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
