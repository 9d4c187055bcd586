"""iSAM2's spatial keyframes (``keyframe_spacing_m``): which steps enter, consistency, off."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.localization import iter_steps, run_localizer, run_localizer_full
from locmap.metrics import ate
from slam.evaluate import landmark_errors
from slam.isam import ISAM2Slam
from slam.scenarios3d import terrain_loop_log

from ._isam_nees import assert_in_chi2_bounds, causal_pose_nees

X = gtsam.symbol_shorthand.X


def _keyframe_steps(log, spacing_m: float, revisit_m: float) -> list[int]:
    """The rule of ``ISAM2Slam(keyframe_spacing_m=, keyframe_revisit_m=)`` written out over the
    log's odometry and known ids: the observing steps whose observations enter the smoother."""
    path, last_kf, last_seen, out = 0.0, 0.0, {}, []
    for st in iter_steps(log):
        if st.index > 0:
            path += math.hypot(st.odom[0], st.odom[1])
        ids = st.landmark_id.tolist()
        if not ids:
            continue
        revisit = any(path - last_seen.get(i, -math.inf) >= revisit_m for i in ids)
        if st.index == 0 or path - last_kf >= spacing_m or revisit:
            out.append(st.index)
            last_kf = path
            last_seen.update({i: path for i in ids})
    return out


def _pose_steps(loc) -> list[int]:
    values = loc._isam.calculateEstimate()
    keys = [k for k in values.keys() if chr(gtsam.Symbol(k).chr()) == "x"]
    return sorted(gtsam.Symbol(k).index() for k in keys)


@pytest.mark.parametrize(("spacing_m", "revisit_m"), [(0.3, 5.0), (1.0, 2.0)])
def test_only_the_rules_keyframes_are_poses(spacing_m, revisit_m):
    log = terrain_loop_log(3, n_steps=300)
    loc = ISAM2Slam(noise=log.noise, keyframe_spacing_m=spacing_m, keyframe_revisit_m=revisit_m)
    traj, _ = run_localizer(log, loc)
    expected = _keyframe_steps(log, spacing_m, revisit_m)
    assert _pose_steps(loc) == expected
    observing = np.unique(log.landmarks.step)
    assert loc.spaced_out_steps == observing.size - len(expected) > 0
    # every landmark still has its first sighting in the graph, and the run stays accurate
    assert len(loc.landmark_map()[1]) == np.unique(log.landmarks.id).size
    assert traj.xyz.shape[0] == log.n_steps
    assert ate(traj, log.truth_trajectory()).rmse < 0.05


def test_zero_spacing_is_every_observing_step_to_the_byte():
    """0 (the default) keeps every observing step; so does a spacing below one step's path,
    through the spatial branch (association first): the same bytes."""
    log = terrain_loop_log(5, n_steps=200)
    runs = []
    for spacing in (0.0, 1e-9):
        loc = ISAM2Slam(noise=log.noise, keyframe_spacing_m=spacing)
        traj, _ = run_localizer(log, loc)
        assert loc.spaced_out_steps == 0
        runs.append((traj.xyz.tobytes(), traj.quat_xyzw.tobytes()))
    assert runs[0] == runs[1]
    assert ISAM2Slam().keyframe_spacing_m == 0.0


def test_noiseless_run_with_spatial_keyframes_converges_to_truth():
    log = terrain_loop_log(4, n_steps=200, noiseless=True)
    loc = ISAM2Slam(noise=log.noise, keyframe_spacing_m=0.5)
    traj, _, z_var = run_localizer_full(log, loc)
    truth = log.truth_trajectory()
    assert loc.spaced_out_steps > 0
    assert ate(traj, truth).rmse < 1e-3
    assert np.abs(traj.xyz[:, 2] - truth.xyz[:, 2]).max() < 5e-3
    assert z_var is not None and np.all(z_var >= 0)


def test_spatial_keyframes_with_unknown_association():
    """The association runs on every observing step (a new landmark makes a keyframe), so the
    map has no spurious landmark and the path stays on the known-id run's."""
    log = terrain_loop_log(9, n_steps=300, known_association=False)
    loc = ISAM2Slam(noise=log.noise, association="nn", keyframe_spacing_m=0.5)
    traj, _ = run_localizer(log, loc)
    assert loc.spaced_out_steps > 0
    m = landmark_errors(loc.landmark_map()[0][:, :2], log.world_landmarks[:, :2])
    assert m.n_spurious == 0 and m.n_estimated == m.n_matched
    assert ate(traj, log.truth_trajectory()).rmse < 0.1


def test_spatial_keyframe_pose_nees_over_10_runs_lies_in_chi2_bounds():
    """Left-out observations are information not used, none counted twice: the causal
    4-DoF estimates stay consistent."""

    def spaced_out(loc):
        assert loc.spaced_out_steps > 100

    per_run = causal_pose_nees(range(100, 110), 300, check=spaced_out, keyframe_spacing_m=0.3)
    assert_in_chi2_bounds(per_run, 0.8)


@pytest.mark.parametrize(
    "params",
    [
        {"keyframe_spacing_m": -0.1},
        {"keyframe_spacing_m": math.inf},
        {"keyframe_spacing_m": "far"},
        {"keyframe_revisit_m": 0.0},
        {"keyframe_revisit_m": math.nan},
    ],
)
def test_bad_keyframe_distances_are_config_errors(params):
    name = next(iter(params))
    with pytest.raises(ConfigError, match=name):
        ISAM2Slam(**params)
