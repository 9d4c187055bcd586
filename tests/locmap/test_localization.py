import importlib.metadata

import numpy as np
import pytest

import locmap.localization as loc
from locmap.errors import ConfigError, InputError, UnknownNameError
from locmap.localization import (
    PoseEstimate,
    available_localizers,
    initial_estimate,
    iter_steps,
    localizer_info,
    make_localizer,
    register,
    run_localizer,
    unregister,
)
from locmap.registry import RegistryWarning
from locmap.testing import check_localizer, make_synthetic_log
from locmap.trajectory import Trajectory

CORE = {"ground-truth", "dead-reckoning", "perturbed-truth"}


def test_core_localizers_registered_and_entry_points_declared():
    assert CORE <= set(available_localizers())
    eps = {ep.name for ep in importlib.metadata.entry_points(group=loc.ENTRY_POINT_GROUP)}
    assert CORE <= eps, "pyproject.toml must declare the core localizers as entry points"


@pytest.mark.parametrize("name", sorted(set(available_localizers())))
def test_every_registered_localizer_keeps_the_contract(name, short_log):
    report = check_localizer(name, short_log)
    assert report["n_steps"] == short_log.n_steps
    assert np.isfinite(report["ate_m"])


def test_unknown_name_suggests_close_match():
    with pytest.raises(UnknownNameError, match="did you mean 'dead-reckoning'"):
        make_localizer("dead-reckonin")


def test_bad_parameters_are_config_errors():
    with pytest.raises(ConfigError, match="perturbed-truth"):
        make_localizer("perturbed-truth", drift=0.1)
    with pytest.raises(ConfigError, match="drift_xy_per_m"):
        make_localizer("perturbed-truth", drift_xy_per_m=-1.0)


def test_log_noise_is_passed_to_noise_parameter():
    log = make_synthetic_log(seed=0, n_steps=10)
    dr = make_localizer("dead-reckoning", log=log)
    assert dr.noise is log.noise


def test_register_third_party_and_conflicts():
    class Stay:
        """Never moves."""

        name = "stay"
        uses_truth = False

        def __init__(self, speed: float = 0.0):
            self.speed = speed

        def reset(self, initial, *, seed=None):
            self.p = initial.se2

        def step(self, step):
            return PoseEstimate.from_se2(self.p, np.eye(3))

        def finalize(self):
            return None

    register("stay", Stay)
    try:
        assert "stay" in available_localizers()
        assert localizer_info("stay") == {
            "name": "stay",
            "summary": "Never moves.",
            "params": {"speed": 0.0},
        }
        check_localizer("stay")
        with pytest.warns(RegistryWarning, match="registered already"):
            register("stay", lambda: None)
        register("stay", Stay, overwrite=True)
        assert make_localizer("stay").speed == 0.0
    finally:
        unregister("stay")
    assert "stay" not in available_localizers()
    with pytest.raises(ConfigError):
        register("", Stay)
    with pytest.raises(ConfigError):
        register("x", 3)


def test_entry_point_plugins_load_lazily(monkeypatch, capsys):
    class EP:
        def __init__(self, name, value, target):
            self.name, self.value, self._t = name, value, target

        def load(self):
            if isinstance(self._t, Exception):
                raise self._t
            return self._t

    from locmap.localizers import DeadReckoning

    fake = [EP("plugin-dr", "pkg:DR", DeadReckoning), EP("broken", "pkg:X", ImportError("no pkg"))]
    monkeypatch.setattr(loc.LOCALIZERS, "_loaded", False)
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: fake)
    try:
        names = available_localizers()
        assert "plugin-dr" in names and "broken" not in names
        assert "cannot load localizer plug-in 'broken'" in capsys.readouterr().err
    finally:
        unregister("plugin-dr")
        unregister("broken")


def test_pose_estimate_validation():
    PoseEstimate(0, 0, 4.0, np.zeros((3, 3)))
    assert PoseEstimate(0, 0, 4.0, np.eye(3)).yaw == pytest.approx(4.0 - 2 * np.pi)
    with pytest.raises(InputError, match="symmetric"):
        PoseEstimate(0, 0, 0, np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]]))
    with pytest.raises(InputError, match="positive semi-definite"):
        PoseEstimate(0, 0, 0, -np.eye(3))
    with pytest.raises(InputError, match="not finite"):
        PoseEstimate(np.nan, 0, 0, np.eye(3))
    with pytest.raises(InputError, match=r"\(3, 3\)"):
        PoseEstimate(0, 0, 0, np.eye(2))
    with pytest.raises(InputError, match="T_world_base"):
        PoseEstimate(0, 0, 0, np.eye(3), T_world_base=np.eye(3))


def test_pose_estimate_fast_checks_decide_as_numpy():
    """The float fast paths of the covariance check and the yaw wrap against numpy."""
    from locmap.geometry import wrap_angle

    rng = np.random.default_rng(0)
    edges = [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -0.0, 1e-300, -1e-17, 1e300]
    edges += [np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), np.nextafter(-np.pi, -4)]
    for a in np.concatenate([rng.normal(0, 10, 2000), edges]):
        assert loc._wrap_scalar(float(a)) == wrap_angle(a)

    def numpy_verdict(P):  # the check as it was written with numpy reductions
        scale = max(float(np.abs(P).max()), 1e-300)
        if np.abs(P - P.T).max() > 1e-9 * scale + 1e-15:
            return "symmetric"
        if np.linalg.eigvalsh(P).min() < -1e-9 * scale - 1e-15:
            return "semi-definite"
        return "ok"

    verdicts = set()
    for _ in range(3000):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        ev = rng.choice([1.0, 1e-3, 1e-9, 1e-12, 0.0, -1e-11, -1e-8, -1e-3], size=3)
        P = Q @ np.diag(ev * 10 ** rng.uniform(-4, 3)) @ Q.T
        P = 0.5 * (P + P.T)
        if rng.random() < 0.1:
            P[0, 1] += rng.normal() * 1e-6 * np.abs(P).max()
        want = numpy_verdict(P)
        verdicts.add(want)
        if want == "ok":
            loc._check_cov(P)
        else:
            with pytest.raises(InputError, match=want):
                loc._check_cov(P)
    assert verdicts == {"ok", "symmetric", "semi-definite"}


def test_iter_steps_groups_landmarks_and_hides_truth(short_log):
    steps = list(iter_steps(short_log))
    assert len(steps) == short_log.n_steps
    assert all(s.truth_xyz is None and s.truth_se2 is None for s in steps)
    assert sum(len(s.landmark_range_m) for s in steps) == len(short_log.landmarks)
    i = int(short_log.landmarks.step[-1])
    mask = short_log.landmarks.step == i
    np.testing.assert_array_equal(steps[i].landmark_id, short_log.landmarks.id[mask])
    np.testing.assert_array_equal(steps[0].odom, 0.0)
    assert steps[3].imu[2] == short_log.imu_gyro[3, 2]
    with_truth = list(iter_steps(short_log, with_truth=True))
    np.testing.assert_array_equal(with_truth[5].truth_xyz, short_log.truth_xyz[5])


def test_run_localizer_ground_truth_is_exact(short_log):
    traj, covs = run_localizer(short_log, make_localizer("ground-truth"))
    np.testing.assert_allclose(traj.xyz, short_log.truth_xyz, atol=1e-12)
    assert np.all(covs == 0)
    assert initial_estimate(short_log).x == short_log.truth_xyz[0, 0]


def test_run_localizer_rejects_bad_localizers(short_log):
    class NotOne:
        pass

    with pytest.raises(InputError, match="Localizer protocol"):
        run_localizer(short_log, NotOne())

    class Liar:
        name = "liar"
        uses_truth = False

        def reset(self, initial, *, seed=None):
            pass

        def step(self, step):
            return (0, 0, 0)

        def finalize(self):
            return None

    with pytest.raises(InputError, match="not a PoseEstimate"):
        run_localizer(short_log, Liar())

    class BadSmoother(Liar):
        def step(self, step):
            return PoseEstimate(0, 0, 0, np.eye(3))

        def finalize(self):
            return Trajectory([0.0], [[0, 0, 0]], [[0, 0, 0, 1.0]])

    with pytest.raises(InputError, match="finalize"):
        run_localizer(short_log, BadSmoother())


def test_smoother_finalize_replaces_poses(short_log):
    class Smoother:
        name = "smoother"
        uses_truth = False

        def reset(self, initial, *, seed=None):
            pass

        def step(self, step):
            return PoseEstimate(0, 0, 0, np.eye(3))

        def finalize(self):
            return short_log.truth_trajectory()

    traj, _ = run_localizer(short_log, Smoother())
    assert traj.equals(short_log.truth_trajectory())


def test_check_localizer_catches_violations(short_log):
    class Cheat:
        """Reads the truth through a back door while claiming it does not."""

        name = "cheat"
        uses_truth = False

        def __init__(self, log):
            self.log = log

        def reset(self, initial, *, seed=None):
            pass

        def step(self, step):
            return PoseEstimate.from_se2(self.log.truth_xyz[step.index], np.eye(3))

        def finalize(self):
            return None

    from locmap import testing

    orig = testing._scramble_truth
    holder = {}

    def scramble(log, seed):
        holder["log"] = orig(log, seed)
        return holder["log"]

    class Cheat2(Cheat):
        def step(self, step):
            src = holder.get("log", short_log) if step.index else short_log
            return PoseEstimate(float(src.truth_xyz[step.index, 0]), 0.0, 0.0, np.eye(3))

    testing._scramble_truth = scramble
    try:
        with pytest.raises(AssertionError, match="truth changes"):
            check_localizer(Cheat2(short_log), short_log)
    finally:
        testing._scramble_truth = orig

    class Unseeded:
        name = "unseeded"
        uses_truth = False

        def reset(self, initial, *, seed=None):
            self.rng = np.random.default_rng()

        def step(self, step):
            return PoseEstimate(*self.rng.normal(size=3), np.eye(3))

        def finalize(self):
            return None

    with pytest.raises(AssertionError, match="same seed"):
        check_localizer(Unseeded(), short_log)
    with pytest.raises(AssertionError, match="same seed"):
        check_localizer(Unseeded, short_log)

    class DrawsAtInit(Unseeded):
        def __init__(self):
            self.offset = np.random.default_rng().normal()

        def reset(self, initial, *, seed=None):
            pass

        def step(self, step):
            return PoseEstimate(self.offset, 0.0, 0.0, np.eye(3))

    with pytest.raises(AssertionError, match="fresh instance"):
        check_localizer(DrawsAtInit, short_log)
    with pytest.raises(AssertionError, match="not a name"):
        check_localizer(3, short_log)


def test_log_anchors_and_survey_reach_factories():
    log = make_synthetic_log(seed=0, n_steps=10)
    seen = {}

    def factory(anchors=None, survey=None):
        seen.update(anchors=anchors, survey=survey)
        from locmap.localizers import DeadReckoning

        return DeadReckoning()

    register("needs-survey", factory)
    try:
        make_localizer("needs-survey", log=log)
    finally:
        unregister("needs-survey")
    assert seen["anchors"] is log.rssi_anchors
    assert seen["survey"][0] is log.survey_xy and seen["survey"][1] is log.survey_rssi_dbm


def test_algorithm_version_defaults_to_1_and_is_checked():
    from locmap.localization import localizer_algorithm_version

    assert localizer_algorithm_version("dead-reckoning") == 1
    assert localizer_algorithm_version("isam2") == 3

    class Odd:
        algorithm_version = "2"

    register("odd-version", Odd)
    try:
        with pytest.raises(ConfigError, match="odd-version.*algorithm_version"):
            localizer_algorithm_version("odd-version")
        # a study names it before anything runs, as for its other fields
        from locmap.study.config import LocalizerSpec, StudyConfig, resolve_study

        cfg = StudyConfig(localizers=(LocalizerSpec("x", "dead-reckoning"),))
        resolve_study(cfg)
        bad = StudyConfig(localizers=(LocalizerSpec("x", "odd-version"),))
        with pytest.raises(ConfigError, match=r"localizers\[0\]\.name: .*algorithm_version"):
            resolve_study(bad)
    finally:
        unregister("odd-version")


def test_localize_stage_key_carries_a_raised_algorithm_version(tmp_path):
    """Version 1 leaves the key as before (cached runs stay valid); a raised one joins it."""
    from locmap.study import stages
    from locmap.study.config import LocalizerSpec

    seen = []

    class Cache:
        root = tmp_path

        def run(self, stage, inputs, compute):
            seen.append((stage, dict(inputs)))
            return tmp_path

    explore = tmp_path / "0123abcd"
    explore.mkdir()
    for name in ("dead-reckoning", "isam2"):
        stages._stage_localize(Cache(), explore, LocalizerSpec(name, name, {}), 0)
    (s0, dr), (s1, isam) = seen
    assert s0 == s1 == "localize"
    assert dr == {
        "explore": "0123abcd",
        "name": "dead-reckoning",
        "params": {},
        "seed": 0,
        "outputs": 2,
    }
    assert isam["algorithm_version"] == 3
