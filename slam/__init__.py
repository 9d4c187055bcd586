"""SLAM localizers: EKF-SLAM, FastSLAM 1.0 / 2.0 and GTSAM iSAM2 over range-bearing landmarks.

Registered localizers (``locmap.make_localizer(name, log=log, **params)``):

* ``ekf-slam``: :class:`~slam.ekf.EKFSlam`, O(K^2) sparse symmetric (lower-triangle) updates;
* ``fastslam1`` / ``fastslam2``: :class:`~slam.fastslam.FastSLAM1` /
  :class:`~slam.fastslam.FastSLAM2`, vectorised over particles;
* ``isam2``: :class:`~slam.isam.ISAM2Slam`, GTSAM's incremental smoother.

All take ``noise`` (the log's :class:`~locmap.sensorlog.SensorNoise` by default) and
``association`` = ``"auto" | "known" | "nn" | "jcbb"`` with Mahalanobis ``gate`` and
``new_threshold`` (:mod:`slam.association`). They are declared as entry points of the
``locmap.localizers`` group, and each module also registers its localizers when imported.
Submodules load on first use; gtsam only when an ``isam2`` localizer is built.
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

# public name -> submodule, loaded on first access (so that the CLI provider stays cheap)
__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "DEFAULT_GATE": "association",
        "DEFAULT_NEW_THRESHOLD": "association",
        "DISCARD": "association",
        "NEW": "association",
        "chi2_gate": "association",
        "jcbb": "association",
        "mahalanobis_sq": "association",
        "nearest_neighbor": "association",
        "EKFSlam": "ekf",
        "MapErrors": "evaluate",
        "landmark_errors": "evaluate",
        "observed_landmarks": "evaluate",
        "score_run": "evaluate",
        "FastSLAM1": "fastslam",
        "FastSLAM2": "fastslam",
        "effective_sample_size": "fastslam",
        "systematic_resample": "fastslam",
        "ISAM2Slam": "isam",
        "inverse_observation": "models",
        "motion_model": "models",
        "observation_model": "models",
        "large_loop_log": "scenarios",
        "pythonrobotics_log": "scenarios",
        "pythonrobotics_noise": "scenarios",
    },
)
