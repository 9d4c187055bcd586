import json
import time
from dataclasses import asdict

import h5py
import numpy as np
import pytest

from locmap.errors import DatasetFormatError, InputError
from locmap.sensorlog import (
    FORMAT_VERSION,
    DepthFrames,
    SensorLog,
    SensorNoise,
    read_sensorlog,
    write_sensorlog,
)
from locmap.testing import make_synthetic_log


def _with_frames(log):
    rng = np.random.default_rng(0)
    log.frames = DepthFrames(
        step=np.array([0, 5, 9]),
        depth_mm=rng.integers(0, 8000, size=(3, 12, 16)).astype(np.uint16),
        K=np.array([[10.0, 0, 8], [0, 10.0, 6], [0, 0, 1]]),
        T_base_cam=np.eye(4),
    )
    log.validate()
    return log


def _assert_same(a: SensorLog, b: SensorLog):
    for name in (
        "t",
        "truth_xyz",
        "truth_quat_xyzw",
        "odom_delta",
        "imu_rpy",
        "imu_gyro",
        "world_landmarks",
        "rssi_dbm",
        "rssi_anchors",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("step", "range_m", "bearing_rad", "id"):
        np.testing.assert_array_equal(getattr(a.landmarks, name), getattr(b.landmarks, name))
    assert a.world_id == b.world_id and a.seed == b.seed and a.config == b.config
    assert a.noise == b.noise


def test_round_trip_bitwise(tmp_path):
    log = _with_frames(make_synthetic_log(seed=4, n_steps=40))
    path = write_sensorlog(tmp_path / "run.h5", log)
    back = read_sensorlog(path)
    _assert_same(log, back)
    np.testing.assert_array_equal(back.frames.depth_mm, log.frames.depth_mm)
    assert back.frames.depth_mm.dtype == np.uint16
    np.testing.assert_array_equal(back.frames.K, log.frames.K)
    light = read_sensorlog(path, frames=False)
    assert len(light.frames) == 0
    with h5py.File(path) as h5:
        assert h5["meta"].attrs["format_version"] == FORMAT_VERSION
        assert h5["frames/depth"].chunks == (1, 12, 16)
        assert h5["truth/xyz"].compression == "gzip"


def test_same_seed_same_bytes(tmp_path):
    a = write_sensorlog(tmp_path / "a.h5", make_synthetic_log(seed=2, n_steps=30))
    b = write_sensorlog(tmp_path / "b.h5", make_synthetic_log(seed=2, n_steps=30))
    read_a, read_b = read_sensorlog(a), read_sensorlog(b)
    _assert_same(read_a, read_b)
    c = make_synthetic_log(seed=3, n_steps=30)
    assert not np.array_equal(c.odom_delta, read_a.odom_delta)


def test_same_log_same_bytes(tmp_path):
    """No timestamps in the file: writing the same log twice gives identical bytes."""
    log = _with_frames(make_synthetic_log(seed=5, n_steps=25))
    a = write_sensorlog(tmp_path / "a.h5", log)
    time.sleep(1.1)  # HDF5 timestamps have a resolution of one second
    b = write_sensorlog(tmp_path / "b.h5", log)
    assert a.read_bytes() == b.read_bytes()


def test_no_seed_and_no_rssi(tmp_path):
    log = make_synthetic_log(seed=None, n_steps=20, n_anchors=0)
    log.seed = None
    back = read_sensorlog(write_sensorlog(tmp_path / "x.h5", log))
    assert back.seed is None and back.rssi_dbm is None and back.frames is None


def test_truncated_file(tmp_path):
    path = write_sensorlog(tmp_path / "run.h5", make_synthetic_log(seed=0, n_steps=50))
    data = path.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetFormatError, match="cut.h5"):
        read_sensorlog(tmp_path / "cut.h5")
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(DatasetFormatError, match="not a readable HDF5"):
        read_sensorlog(tmp_path / "text.h5")
    with pytest.raises(DatasetFormatError, match="no such file"):
        read_sensorlog(tmp_path / "nope.h5")


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda h5: h5["meta"].attrs.__setitem__("format_version", 99), "/meta@format_version"),
        (lambda h5: h5["meta"].attrs.__delitem__("format_version"), "/meta@format_version"),
        (lambda h5: h5.__delitem__("imu"), "/imu/rpy"),
        (lambda h5: h5["landmarks"].__delitem__("bearing"), "/landmarks/bearing"),
        (lambda h5: h5.__delitem__("meta"), "/meta"),
        (lambda h5: h5["meta"].attrs.__setitem__("config", "{not json"), "/meta@config"),
        (lambda h5: h5["meta"].attrs.__setitem__("noise", '{"bogus": 1}'), "/meta@noise"),
    ],
)
def test_missing_or_wrong_parts_name_the_field(tmp_path, mutate, field):
    path = write_sensorlog(tmp_path / "run.h5", make_synthetic_log(seed=0, n_steps=20))
    with h5py.File(path, "a") as h5:
        mutate(h5)
    with pytest.raises(DatasetFormatError) as exc:
        read_sensorlog(path)
    assert exc.value.field == field and "run.h5" in str(exc.value)


def test_inconsistent_shapes_on_disk(tmp_path):
    path = write_sensorlog(tmp_path / "run.h5", make_synthetic_log(seed=0, n_steps=20))
    with h5py.File(path, "a") as h5:
        del h5["odom/delta"]
        h5["odom/delta"] = np.zeros((19, 3))
    with pytest.raises(DatasetFormatError) as exc:
        read_sensorlog(path)
    assert exc.value.field == "/odom/delta" and "(20, 3)" in str(exc.value)


def test_validation_in_memory():
    log = make_synthetic_log(seed=0, n_steps=20)
    with pytest.raises(InputError, match="odom_delta"):
        SensorLog(
            log.t, log.truth_xyz, log.truth_quat_xyzw, log.odom_delta[:5], log.imu_rpy, log.imu_gyro
        )
    bad = log.truth_xyz.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="row 3"):
        SensorLog(log.t, bad, log.truth_quat_xyzw, log.odom_delta, log.imu_rpy, log.imu_gyro)
    log.landmarks.range_m[0] = -1.0
    with pytest.raises(InputError, match="ranges"):
        log.validate()
    with pytest.raises(InputError, match="SensorNoise"):
        SensorNoise(odom_xy_per_m=-1)


def test_failed_write_keeps_the_old_file(tmp_path):
    path = write_sensorlog(tmp_path / "run.h5", make_synthetic_log(seed=0, n_steps=20))
    before = path.read_bytes()
    log = make_synthetic_log(seed=1, n_steps=20)
    log.imu_rpy = log.imu_rpy[:3]  # invalid: the write must refuse before touching the file
    with pytest.raises(InputError):
        write_sensorlog(path, log)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_odometry_noise_model():
    n = SensorNoise(
        odom_xy_per_m=0.1,
        odom_yaw_per_rad=0.2,
        odom_yaw_per_m=0.0,
        odom_floor_m=0.0,
        odom_floor_rad=0.0,
    )
    np.testing.assert_allclose(n.odom_std([3.0, 4.0, -0.5]), [0.5, 0.5, 0.1])
    np.testing.assert_allclose(np.diag(n.odom_cov([3.0, 4.0, -0.5])), [0.25, 0.25, 0.01])
    # one increment (the filters' per-step path, on Python floats) equals the batched rows
    deltas = np.random.default_rng(0).normal(0, 0.2, (200, 3))
    for noise in (SensorNoise(), SensorNoise(odom_lateral_per_m=0.0)):
        rows = noise.odom_std(deltas)
        assert all(np.array_equal(noise.odom_std(d), r) for d, r in zip(deltas, rows))


def test_survey_round_trip_and_validation(tmp_path):
    log = make_synthetic_log(seed=0, n_steps=20)
    assert log.survey_xy.shape[1] == 2 and log.survey_rssi_dbm.shape[1] == log.rssi_anchors.shape[0]
    back = read_sensorlog(write_sensorlog(tmp_path / "s.h5", log))
    np.testing.assert_array_equal(back.survey_xy, log.survey_xy)
    np.testing.assert_array_equal(back.survey_rssi_dbm, log.survey_rssi_dbm)
    log.survey_rssi_dbm = log.survey_rssi_dbm[:, :2]
    with pytest.raises(InputError, match="survey_rssi_dbm"):
        log.validate()


def _write_format_1_by_hand(path, log: SensorLog) -> None:
    """The layout locmap wrote before format 2: no elevation, (L, 2) world landmarks."""
    old_noise = {
        k: v
        for k, v in asdict(log.noise).items()
        if k not in ("landmark_elevation_rad", "odom_lateral_per_m")  # fields added in format 2
    }
    with h5py.File(path, "w") as h5:
        meta = h5.create_group("meta")
        meta.attrs["format_version"] = 1
        meta.attrs["world_id"] = log.world_id
        meta.attrs["seed"] = int(log.seed)
        meta.attrs["has_seed"] = True
        meta.attrs["config"] = json.dumps(log.config, sort_keys=True)
        meta.attrs["noise"] = json.dumps(old_noise, sort_keys=True)
        h5["truth/t"] = log.t
        h5["truth/xyz"] = log.truth_xyz
        h5["truth/quat_xyzw"] = log.truth_quat_xyzw
        h5["odom/t"] = log.t
        h5["odom/delta"] = log.odom_delta
        h5["imu/rpy"] = log.imu_rpy
        h5["imu/gyro"] = log.imu_gyro
        h5["landmarks/step"] = log.landmarks.step
        h5["landmarks/range"] = log.landmarks.range_m
        h5["landmarks/bearing"] = log.landmarks.bearing_rad
        h5["landmarks/id"] = log.landmarks.id
        h5["world/landmarks"] = log.world_landmarks[:, :2]
        h5["rssi/values"] = log.rssi_dbm
        h5["rssi/anchors"] = log.rssi_anchors


def test_format_1_log_loads_planar_and_a_planar_localizer_runs_on_it(tmp_path):
    from locmap.localization import make_localizer, run_localizer
    from locmap.metrics import ate

    log = make_synthetic_log(seed=6, n_steps=150)
    assert log.world_landmarks.shape[1] == 2 and log.landmarks.elevation_rad is None
    path = tmp_path / "v1.h5"
    _write_format_1_by_hand(path, log)
    back = read_sensorlog(path)
    assert back.landmarks.elevation_rad is None and not back.landmarks.has_elevation
    assert back.world_landmarks.shape == (log.world_landmarks.shape[0], 2)
    _assert_same(log, back)  # the noise fields format 1 lacks take their defaults
    loc = make_localizer("ekf-slam", log=back)
    traj, cov = run_localizer(back, loc, seed=0, progress=False)
    assert traj.xyz.shape == (back.n_steps, 3) and cov.shape == (back.n_steps, 3, 3)
    assert np.all(np.isfinite(traj.xyz)) and np.all(np.isfinite(cov))
    # planar mode: the same numbers as on the in-memory log
    ref, ref_cov = run_localizer(log, make_localizer("ekf-slam", log=log), seed=0, progress=False)
    np.testing.assert_array_equal(traj.xyz, ref.xyz)
    np.testing.assert_array_equal(cov, ref_cov)
    assert ate(traj, back.truth_trajectory()).translation.rmse < 0.5


def test_format_2_round_trip_with_elevation(tmp_path):
    log = make_synthetic_log(seed=7, n_steps=60)
    rng = np.random.default_rng(1)
    log.landmarks.elevation_rad = rng.uniform(-0.5, 0.5, len(log.landmarks))
    z = rng.uniform(-1.0, 2.0, log.world_landmarks.shape[0])
    log.world_landmarks = np.column_stack([log.world_landmarks, z])
    log.validate()
    back = read_sensorlog(write_sensorlog(tmp_path / "v2.h5", log))
    assert back.landmarks.has_elevation
    np.testing.assert_array_equal(back.landmarks.elevation_rad, log.landmarks.elevation_rad)
    _assert_same(log, back)
    with h5py.File(tmp_path / "v2.h5") as h5:
        assert h5["meta"].attrs["format_version"] == FORMAT_VERSION == 2
    log.landmarks.elevation_rad = log.landmarks.elevation_rad[:-1]
    with pytest.raises(InputError, match="elevation"):
        log.validate()
