"""locmap: how localization error turns into map error, and map error into traversability mistakes.

The core package holds the shared types (trajectories, sensor logs, height maps), the
Localizer plug-in point and its registry, the metrics and the glue (configs, parallel
execution, the study pipeline, the CLI). Domain packages: ``rssi``, ``slam``, ``mapping``,
``traversability``.
"""

from locmap.errors import (
    ConfigError,
    DatasetFormatError,
    InputError,
    LocmapError,
    NotAvailableError,
    UnknownNameError,
)
from locmap.localization import (
    Localizer,
    LogStep,
    PoseEstimate,
    available_localizers,
    make_localizer,
    register,
    run_localizer,
)
from locmap.metrics import ate, chi2_bounds, nees, rpe
from locmap.pipeline import LocalizerSpec, ModelSpec, StudyConfig, run_study
from locmap.sensorlog import SensorLog, SensorNoise, read_sensorlog, write_sensorlog
from locmap.trajectory import Trajectory, read_tum, write_tum

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "DatasetFormatError",
    "InputError",
    "Localizer",
    "LocalizerSpec",
    "LocmapError",
    "LogStep",
    "ModelSpec",
    "NotAvailableError",
    "PoseEstimate",
    "SensorLog",
    "SensorNoise",
    "StudyConfig",
    "Trajectory",
    "UnknownNameError",
    "__version__",
    "ate",
    "available_localizers",
    "chi2_bounds",
    "make_localizer",
    "nees",
    "read_sensorlog",
    "read_tum",
    "register",
    "rpe",
    "run_localizer",
    "run_study",
    "write_sensorlog",
    "write_tum",
]
