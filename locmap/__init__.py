"""locmap: how localization error turns into map error, and map error into traversability mistakes.

The core package holds the shared types (trajectories, sensor logs, height maps), the
Localizer plug-in point and its registry, the metrics and the glue (configs, parallel
execution). It imports no domain package and nothing heavy: every name below loads its
module on first use, so ``import locmap`` is cheap. Domain packages: ``locmap.sim``,
``slam``, ``rssi``, ``mapping``, ``traversability``; the top layer: ``locmap.study`` and the
``locmap`` command (``locmap.cli``).
"""

from locmap._lazy import lazy_exports

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "ConfigError": "errors",
        "DatasetFormatError": "errors",
        "InputError": "errors",
        "LocmapError": "errors",
        "NotAvailableError": "errors",
        "UnknownNameError": "errors",
        "Registry": "registry",
        "Localizer": "localization",
        "LogStep": "localization",
        "PoseEstimate": "localization",
        "available_localizers": "localization",
        "make_localizer": "localization",
        "register": "localization",
        "run_localizer": "localization",
        "ate": "metrics",
        "chi2_bounds": "metrics",
        "nees": "metrics",
        "rpe": "metrics",
        "SensorLog": "sensorlog",
        "SensorNoise": "sensorlog",
        "read_sensorlog": "sensorlog",
        "write_sensorlog": "sensorlog",
        "Trajectory": "trajectory",
        "read_tum": "trajectory",
        "write_tum": "trajectory",
    },
)
__all__ = [*__all__, "__version__"]
