import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locmap.errors import DatasetFormatError, InputError
from locmap.geometry import wrap_angle
from locmap.trajectory import Trajectory, read_tum, write_tum


def _random_traj(n=50, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.2, n)) + 1e9  # large epoch stamps, as real logs have
    xyz = rng.normal(size=(n, 3)) * 100
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Trajectory(t, xyz, q)


def test_tum_round_trip_is_exact(tmp_path):
    traj = _random_traj()
    path = write_tum(tmp_path / "a.tum", traj, header="made by a test\nsecond line")
    text = path.read_text()
    assert text.startswith("# made by a test\n# second line\n")
    back = read_tum(path)
    assert back.equals(traj)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_tum_round_trip_property(tmp_path_factory, seed):
    traj = _random_traj(n=7, seed=seed)
    path = tmp_path_factory.mktemp("tum") / "t.tum"
    assert read_tum(write_tum(path, traj)).equals(traj)


def test_se2_views():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi / 2], [1.0, 1.0, np.pi - 1e-9]])
    traj = Trajectory.from_se2([0.0, 1.0, 2.0], poses, z=0.3)
    np.testing.assert_allclose(traj.se2[:, :2], poses[:, :2])
    np.testing.assert_allclose(wrap_angle(traj.yaw - poses[:, 2]), 0, atol=1e-9)
    np.testing.assert_allclose(traj.xyz[:, 2], 0.3)
    inc = traj.se2_increments()
    np.testing.assert_allclose(inc[0], [1.0, 0.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(inc[1], [1.0, 0.0, np.pi / 2], atol=1e-8)
    assert traj.path_length() == pytest.approx(2.0)
    np.testing.assert_allclose(traj.distances(), [0, 1, 2])
    T = traj.matrices()
    assert Trajectory.from_matrices(traj.t, T).se2 == pytest.approx(traj.se2)
    assert len(traj[1:]) == 2 and len(traj[0]) == 1 and len(traj[-1]) == 1


def test_associate_matches_nearest_within_tolerance():
    a = Trajectory.from_se2([0.0, 1.0, 2.0, 3.0], np.zeros((4, 3)))
    b = Trajectory.from_se2([0.004, 0.9, 2.001, 5.0], np.zeros((4, 3)))
    ia, ib = a.associate(b, max_dt=0.01)
    assert ia.tolist() == [0, 2] and ib.tolist() == [0, 2]


@pytest.mark.parametrize(
    "body, line, needle",
    [
        ("0 1 2 3 0 0 0 1\n1 1 2 3 0 0 1\n", 2, "expected 8 columns"),
        ("# header\n0 1 2 x 0 0 0 1\n", 2, "tz"),
        ("0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n", 2, "does not increase"),
        ("0 1 2 3 0 0 0 1\n\n1 1 2 3 0 0 0 2\n", 3, "not unit length"),
        ("0 1 2 nan 0 0 0 1\n", 1, "not finite"),
    ],
)
def test_malformed_tum_names_file_and_line(tmp_path, body, line, needle):
    path = tmp_path / "bad.tum"
    path.write_text(body)
    with pytest.raises(DatasetFormatError) as exc:
        read_tum(path)
    msg = str(exc.value)
    assert f"bad.tum:{line}:" in msg and needle in msg
    assert exc.value.line == line


def test_empty_and_missing_and_binary_files(tmp_path):
    (tmp_path / "empty.tum").write_text("# nothing\n")
    with pytest.raises(DatasetFormatError, match="no poses"):
        read_tum(tmp_path / "empty.tum")
    with pytest.raises(DatasetFormatError, match="no such file"):
        read_tum(tmp_path / "missing.tum")
    (tmp_path / "bin.tum").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(DatasetFormatError, match="cannot read"):
        read_tum(tmp_path / "bin.tum")


def test_trajectory_validation():
    with pytest.raises(InputError, match="xyz"):
        Trajectory([0.0, 1.0], np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(InputError, match="strictly increasing"):
        Trajectory([0.0, 0.0], np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(InputError, match="unit length"):
        Trajectory([0.0], np.zeros((1, 3)), [[0, 0, 0, 2.0]])
    with pytest.raises(InputError, match="non-finite"):
        Trajectory([0.0], [[np.nan, 0, 0]], [[0, 0, 0, 1.0]])


def test_failed_write_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "keep.tum"
    traj = _random_traj(5)
    write_tum(path, traj)
    before = path.read_bytes()
    import os

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_tum(path, _random_traj(5, seed=9))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.tum"]
