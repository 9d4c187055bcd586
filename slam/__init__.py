"""SLAM localizers: EKF-SLAM, FastSLAM 1.0/2.0 and GTSAM iSAM2 (not built yet)."""

__all__: list[str] = []
