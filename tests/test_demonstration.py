"""Demonstration / Reference containers: validation and .npz round trip."""

import zipfile

import numpy as np
import pytest

from lopal import Demonstration, DemonstrationError, Reference, load_demos, save_demos


def make_demo(n=20, d=2, rng=None):
    rng = np.random.default_rng(0) if rng is None else rng
    return Demonstration(
        poses=rng.normal(size=(n, d)),
        penalties=(rng.random(n) > 0.8).astype(float),
        actions=rng.normal(size=(n, 3)),
        observations=rng.normal(size=(n + 1, 5)),
        rewards=rng.normal(size=n),
        terminated=True,
        dt=0.02,
        env_id="lopal/CarTrack-v0",
        meta={"demonstrator": "scripted", "seed": 3},
    )


def test_round_trip_preserves_every_field(tmp_path):
    demo = make_demo()
    path = demo.save(tmp_path / "a.npz")
    back = Demonstration.load(path)
    for name in ("poses", "penalties", "actions", "observations", "rewards"):
        np.testing.assert_array_equal(getattr(back, name), getattr(demo, name))
    assert back.terminated is True and back.truncated is False
    assert back.dt == 0.02 and back.env_id == "lopal/CarTrack-v0"
    assert back.meta == {"demonstrator": "scripted", "seed": 3}


def test_minimal_demo_needs_only_poses_and_penalties(tmp_path):
    demo = Demonstration(poses=np.zeros((4, 6)), penalties=np.zeros(4))
    back = Demonstration.load(demo.save(tmp_path / "m.npz"))
    assert back.actions is None and back.observations is None and back.dt is None
    assert len(back) == 4


def test_save_demos_and_load_directory_sorted(tmp_path):
    demos = [make_demo(n=10 + i) for i in range(3)]
    paths = save_demos(demos, tmp_path / "set")
    assert [p.name for p in paths] == ["demo_000.npz", "demo_001.npz", "demo_002.npz"]
    assert [len(d) for d in load_demos(tmp_path / "set")] == [10, 11, 12]


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("poses", np.full((5, 2), np.nan), "'poses' contains NaN"),
        ("poses", np.zeros(5), "'poses' must have 2 dimension"),
        ("penalties", np.zeros(4), "'penalties' has length 4, expected 5"),
        ("penalties", np.full(5, 2.0), "'penalties' must lie in [0, 1]"),
        ("observations", np.zeros((5, 3)), "'observations' has length 5, expected 6"),
        ("actions", np.array([["a", "b"]] * 5), "'actions' must be numeric"),
    ],
)
def test_invalid_fields_are_named(field, value, message):
    kwargs = dict(poses=np.zeros((5, 2)), penalties=np.zeros(5))
    kwargs[field] = value
    with pytest.raises(DemonstrationError) as info:
        Demonstration(**kwargs)
    assert message in str(info.value)


def test_missing_field_names_file_and_field(tmp_path):
    path = tmp_path / "broken.npz"
    np.savez(path, poses=np.zeros((3, 2)))
    with pytest.raises(DemonstrationError, match=r"broken\.npz: missing required field 'penalties'"):
        Demonstration.load(path)


def test_wrong_dtype_on_disk_names_file_and_field(tmp_path):
    path = tmp_path / "strings.npz"
    np.savez(path, poses=np.array([["x", "y"]]), penalties=np.zeros(1))
    with pytest.raises(DemonstrationError, match=r"strings\.npz: field 'poses' must be numeric"):
        Demonstration.load(path)


def test_nan_on_disk_names_index(tmp_path):
    poses = np.zeros((6, 2))
    poses[4, 1] = np.nan
    path = tmp_path / "nan.npz"
    np.savez(path, poses=poses, penalties=np.zeros(6))
    with pytest.raises(DemonstrationError, match=r"nan\.npz: field 'poses' contains NaN .*index 4"):
        Demonstration.load(path)


def test_object_arrays_are_refused_without_unpickling(tmp_path):
    path = tmp_path / "pickled.npz"
    np.savez(path, poses=np.array([None, 1], dtype=object), penalties=np.zeros(2))
    with pytest.raises(DemonstrationError, match="'poses' is not a plain array"):
        Demonstration.load(path)


def test_corrupt_and_truncated_files_raise_clear_errors(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive")
    with pytest.raises(DemonstrationError, match="garbage.npz: not a .npz archive") as info:
        Demonstration.load(garbage)
    assert "allow_pickle" not in str(info.value)  # numpy's hint to unpickle: never here
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(DemonstrationError, match="empty.npz: an empty file"):
        Demonstration.load(empty)
    good = make_demo().save(tmp_path / "good.npz")
    data = good.read_bytes()
    torn = tmp_path / "torn.npz"
    torn.write_bytes(data[: len(data) // 2])
    with pytest.raises(DemonstrationError, match="torn.npz"):
        Demonstration.load(torn)


def test_corrupt_member_names_field(tmp_path):
    path = make_demo().save(tmp_path / "member.npz")
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    members["rewards.npy"] = b"\x93NUMPY garbage"
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in members.items():
            zf.writestr(name, blob)
    with pytest.raises(DemonstrationError, match="field 'rewards'"):
        Demonstration.load(path)


def test_empty_directory_is_an_error(tmp_path):
    with pytest.raises(DemonstrationError, match="holds no .npz"):
        load_demos(tmp_path)


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path):
    make_demo().save(tmp_path / "x.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npz"]


def test_reference_checks_lengths():
    m = 5
    Reference(np.linspace(0, 1, m), np.zeros((m, 2)), np.ones(m), np.zeros((m, 2)))
    with pytest.raises(DemonstrationError, match="'twist' must have length 5"):
        Reference(np.linspace(0, 1, m), np.zeros((m, 2)), np.ones(m), np.zeros((4, 2)))
