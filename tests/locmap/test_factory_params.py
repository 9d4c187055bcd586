"""Every built-in localizer factory checks its parameters up front (``check_params``).

A study calls ``factory.check_params(**params)`` before any work; the factory itself runs
the same check, so ``make_localizer`` and ``locmap localize --param`` refuse the same
values with the same one-line ConfigError naming the parameter.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import ConfigError
from locmap.localization import LOCALIZERS, make_localizer
from locmap.localizers import check_count, check_flag, check_noise, check_number
from locmap.sensorlog import SensorNoise, write_sensorlog
from locmap.testing import make_synthetic_log

BUILTIN = (
    "ground-truth",
    "dead-reckoning",
    "perturbed-truth",
    "ekf-slam",
    "fastslam1",
    "fastslam2",
    "isam2",
)
SLAM = ("ekf-slam", "fastslam1", "fastslam2", "isam2")

# (localizer, params, the parameter the message must name)
BAD = [
    ("ground-truth", {"drift": 1.0}, "drift"),
    ("dead-reckoning", {"bogus": 1}, "bogus"),
    ("dead-reckoning", {"noise": 3}, "noise"),
    ("dead-reckoning", {"noise": "big"}, "noise"),
    ("dead-reckoning", {"noise": {"bogus": 1.0}}, "bogus"),
    ("dead-reckoning", {"noise": {"odom_xy_per_m": -1.0}}, "noise.odom_xy_per_m"),
    ("dead-reckoning", {"noise": {"odom_xy_per_m": math.nan}}, "noise.odom_xy_per_m"),
    ("dead-reckoning", {"noise": {"odom_floor_m": True}}, "noise.odom_floor_m"),
    ("dead-reckoning", {"noise": {"rssi_db": "2"}}, "noise.rssi_db"),
    ("perturbed-truth", {"drift_xy_per_m": -1}, "drift_xy_per_m"),
    ("perturbed-truth", {"drift_xy_per_m": math.nan}, "drift_xy_per_m"),
    ("perturbed-truth", {"drift_yaw_per_m": math.inf}, "drift_yaw_per_m"),
    ("perturbed-truth", {"drift_yaw_per_rad": True}, "drift_yaw_per_rad"),
    ("perturbed-truth", {"white_xy_m": "0.1"}, "white_xy_m"),
    ("perturbed-truth", {"white_yaw_rad": -1e-9}, "white_yaw_rad"),
    ("perturbed-truth", {"drift": 0.1}, "drift"),
    *[(n, {"noise": {"landmark_range_m": -0.1}}, "noise.landmark_range_m") for n in SLAM],
    *[(n, {"association": "nearest"}, "association") for n in SLAM],
    *[(n, {"gate": -1.0}, "gate") for n in SLAM],
    *[(n, {"gate": math.nan}, "gate") for n in SLAM],
    *[(n, {"gate": True}, "gate") for n in SLAM],
    *[(n, {"new_threshold": 1.0}, "new_threshold") for n in SLAM],  # below the gate
    *[(n, {"jcbb_prob": 1.5}, "jcbb_prob") for n in SLAM],
    *[(n, {"jcbb_prob": math.nan}, "jcbb_prob") for n in SLAM],
    *[(n, {"z_std_per_m": -0.1}, "z_std_per_m") for n in SLAM],
    *[(n, {"z_std_per_m": "0.1"}, "z_std_per_m") for n in SLAM],
    *[(n, {"particles": 10}, "particles") for n in SLAM],
    *[
        (n, {"n_particles": v}, "n_particles")
        for n in ("fastslam1", "fastslam2")
        for v in (0, -5, 1.5, True, "100", 10**12)
    ],
    *[
        (n, {"resample_threshold": v}, "resample_threshold")
        for n in ("fastslam1", "fastslam2")
        for v in (-0.1, 1.1, math.nan)
    ],
    ("isam2", {"candidate_radius_m": 0.0}, "candidate_radius_m"),
    ("isam2", {"candidate_radius_m": math.nan}, "candidate_radius_m"),
    ("isam2", {"relinearize_threshold": -0.1}, "relinearize_threshold"),
    ("isam2", {"relinearize_skip": 0}, "relinearize_skip"),
    ("isam2", {"relinearize_skip": 2.0}, "relinearize_skip"),
    ("isam2", {"final_batch": 1}, "final_batch"),
    ("isam2", {"root_marginal": "yes"}, "root_marginal"),
    ("isam2", {"fold_blind_steps": None}, "fold_blind_steps"),
    ("isam2", {"keyframes": "yes"}, "keyframes"),
]


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_factory_checks_its_defaults_and_the_logs_noise(name):
    factory = LOCALIZERS.get(name)
    assert callable(factory.check_params)
    factory.check_params()  # the defaults are valid
    if "noise" in inspect.signature(factory).parameters:  # as make_localizer(log=...) fills it
        factory.check_params(noise=SensorNoise())


@pytest.mark.parametrize(
    ("name", "params", "names"),
    BAD,
    ids=[f"{n}-{'-'.join(p)}-{i}" for i, (n, p, _) in enumerate(BAD)],
)
def test_a_bad_parameter_is_one_line_naming_it_in_check_and_factory(name, params, names):
    with pytest.raises(ConfigError) as check:
        LOCALIZERS.get(name).check_params(**params)
    assert names in _one_line(check)
    with pytest.raises(ConfigError) as built:  # the factory runs the same check
        make_localizer(name, **params)
    assert names in _one_line(built)


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("dead-reckoning", {"noise": {"odom_xy_per_m": 0.05, "odom_lateral_per_m": None}}),
        ("perturbed-truth", {"drift_xy_per_m": 0, "white_yaw_rad": np.float32(0.01)}),
        ("ekf-slam", {"association": "jcbb", "gate": 9, "new_threshold": 30.0}),
        ("fastslam1", {"n_particles": np.int64(20), "resample_threshold": 1}),
        ("fastslam2", {"n_particles": 1, "resample_threshold": 0.0}),
        ("isam2", {"relinearize_skip": 1, "root_marginal": None, "final_batch": False}),
    ],
)
def test_valid_parameters_pass_and_build(name, params):
    LOCALIZERS.get(name).check_params(**params)
    make_localizer(name, **params)


def test_an_unknown_parameter_lists_what_the_factory_takes():
    with pytest.raises(ConfigError, match=r"perturbed-truth: unknown parameter 'drift'") as exc:
        LOCALIZERS.get("perturbed-truth").check_params(drift=0.1)
    assert "drift_xy_per_m" in str(exc.value)
    with pytest.raises(ConfigError, match="takes no parameters"):
        LOCALIZERS.get("ground-truth").check_params(seed=1)


def test_too_many_particles_are_refused_before_any_allocation():
    from slam.fastslam import MAX_PARTICLES

    make_localizer("fastslam1", n_particles=MAX_PARTICLES).check_params()
    with pytest.raises(ConfigError, match=r"n_particles: expected an integer in \[1, 100000\]"):
        make_localizer("fastslam2", n_particles=MAX_PARTICLES + 1)


def test_the_checking_kit():
    assert check_number("x", 2, low=0.0, low_open=True) == 2.0
    with pytest.raises(ConfigError, match=r"x: expected a number in \(0, 1\), got 1"):
        check_number("x", 1, low=0, high=1, low_open=True, high_open=True)
    with pytest.raises(ConfigError, match="x: expected a finite number <= 3"):
        check_number("x", 4, high=3)
    assert check_count("n", np.int32(3)) == 3
    with pytest.raises(ConfigError, match="n: expected an integer >= 2, got 1"):
        check_count("n", 1, low=2)
    assert check_flag("f", None, allow_none=True) is None
    with pytest.raises(ConfigError, match="f: expected true or false"):
        check_flag("f", 0)
    assert check_noise({"rssi_db": 3}).rssi_db == 3.0
    noise = SensorNoise(rssi_db=1.0)
    assert check_noise(noise) is noise and check_noise(None) == SensorNoise()


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("fastslam1", {"n_particles": 0}, r"localizers\[0\]\.params: n_particles"),
        ("perturbed-truth", {"drift_xy_per_m": -1}, r"localizers\[0\]\.params: drift_xy_per_m"),
        ("isam2", {"final_batch": "no"}, r"localizers\[0\]\.params: final_batch"),
        ("dead-reckoning", {"noise": {"rssi_db": -2}}, r"params: noise\.rssi_db"),
    ],
)
def test_a_study_refuses_a_bad_parameter_before_any_work(name, params, match):
    from locmap.config import replace
    from locmap.study import LocalizerSpec, StudyConfig, resolve_study

    cfg = replace(StudyConfig(), localizers=(LocalizerSpec("x", name, params),))
    with pytest.raises(ConfigError, match=match):
        resolve_study(cfg)


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "run.h5"
    return write_sensorlog(path, make_synthetic_log(seed=0, n_steps=20))


@pytest.mark.parametrize(
    ("localizer", "param", "names"),
    [
        ("perturbed-truth", "drift_xy_per_m=-1", "drift_xy_per_m"),
        ("perturbed-truth", "drift_xy_per_m=true", "drift_xy_per_m"),
        ("perturbed-truth", "drift_xy_per_m=nan", "drift_xy_per_m"),
        ("dead-reckoning", "noise={odom_xy_per_m=true}", "noise.odom_xy_per_m"),
        ("ground-truth", "foo=1", "foo"),
        ("fastslam1", "n_particles=0", "n_particles"),
        ("fastslam2", "n_particles=1000000000000", "n_particles"),
        ("ekf-slam", "gate=-1", "gate"),
        ("isam2", "relinearize_skip=0", "relinearize_skip"),
    ],
)
def test_localize_refuses_a_bad_param_in_one_line(
    log_path, tmp_path, capsys, localizer, param, names
):
    out = tmp_path / "out.tum"
    argv = ["localize", "--log", str(log_path), "--localizer", localizer, "--param", param]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and names in err, err
    assert not out.exists()
