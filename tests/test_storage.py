"""Files written whole or not at all (refsim.storage).

Contracts: ``atomic_write`` leaves the old file (or no file) and no temporary behind when the
writer raises, even on KeyboardInterrupt; JSON is standard (non-finite numbers become null, NumPy
scalars and arrays plain numbers and lists); ``check_out_folder`` accepts a new, empty or same-scene
run folder and refuses, with a SceneError on the field ``out``, what would lose or mix work.
"""
import json

import numpy as np
import pytest

import refsim
from refsim.storage import (RUN_FILES, atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_npz,
                            check_out_folder, read_json, temp_files)


class Boom(Exception):
    pass


@pytest.mark.parametrize("error", [Boom, KeyboardInterrupt])
@pytest.mark.parametrize("old", [None, b"the old content\n"])
def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path, error, old):
    path = tmp_path / "sub" / "result.json"
    if old is not None:
        path.parent.mkdir()
        path.write_bytes(old)

    def half(fh):
        fh.write(b"{\"half\": ")
        raise error("stopped mid-write")
    with pytest.raises(error):
        atomic_write(path, half)
    assert (path.read_bytes() if path.exists() else None) == old
    assert temp_files(path) == [] and sorted(p.name for p in path.parent.iterdir()) == ([path.name] if old else [])


def test_a_write_replaces_the_file_whole(tmp_path):
    path = tmp_path / "a.bin"
    atomic_write_bytes(path, b"first")
    atomic_write_bytes(path, b"second, longer")
    assert path.read_bytes() == b"second, longer" and temp_files(path) == []
    (tmp_path / ".a.bin.x1.tmp").write_bytes(b"")          # what a killed write leaves: found by temp_files
    (tmp_path / ".b.bin.x2.tmp").write_bytes(b"")          # another file's: not
    assert [p.name for p in temp_files(path)] == [".a.bin.x1.tmp"]


def test_json_is_standard_and_numpy_values_are_plain(tmp_path):
    path = tmp_path / "r.json"
    obj = {"v": np.float64(0.5), "n": np.int64(3), "ok": np.bool_(True), "arr": np.array([1.0, np.nan]),
           "t": (1, np.inf), "nested": {"x": -np.inf, "y": [np.float32(2.0)]}}
    atomic_write_json(path, obj)
    text = path.read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert read_json(path) == {"v": 0.5, "n": 3, "ok": True, "arr": [1.0, None], "t": [1, None],
                               "nested": {"x": None, "y": [2.0]}}
    with pytest.raises(TypeError, match="not JSON serialisable"):
        atomic_write_json(tmp_path / "bad.json", {"f": object()})
    assert not (tmp_path / "bad.json").exists() and temp_files(tmp_path / "bad.json") == []


def test_npz_round_trip_is_bitwise(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {"x": rng.normal(size=(7, 2)), "kind": np.array([0, 1, 2], np.int8)}
    atomic_write_npz(tmp_path / "a.npz", **arrays)
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        for k, a in arrays.items():
            assert np.array_equal(z[k], a) and z[k].dtype == a.dtype


@pytest.fixture(scope="module")
def scenes():
    return refsim.make_scene(method="analytic", concentration=0.1), refsim.make_scene(method="analytic",
                                                                                        concentration=0.2)


def _refused(out, scene, overwrite=False, match=""):
    with pytest.raises(refsim.SceneError, match=match) as err:
        check_out_folder(out, scene, overwrite)
    assert err.value.field == "out" and err.value.value == str(out)


def test_new_empty_and_same_scene_folders_are_accepted(tmp_path, scenes):
    sc, _ = scenes
    new = tmp_path / "a" / "b"
    check_out_folder(new, sc)
    assert new.is_dir() and list(new.iterdir()) == []                 # created; the write probe removed
    (new / "result.json").write_text(json.dumps({"scene": sc.to_dict()}))
    (new / ".result.json.k1.tmp").write_text("{")                      # a killed write's temporary
    check_out_folder(new, sc)
    assert sorted(p.name for p in new.iterdir()) == ["result.json"]    # the temporary is cleaned up


def test_what_would_lose_or_mix_work_is_refused(tmp_path, scenes):
    sc, other = scenes
    afile = tmp_path / "file"
    afile.write_text("x")
    _refused(afile, sc, match="a file of that name")
    _refused(afile, sc, overwrite=True, match="a file of that name")    # never replaced by a folder
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere")
    _refused(link, sc, match="dangling")
    _refused(afile / "sub", sc, overwrite=True, match="create and write")   # cannot be created
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("mine")
    _refused(foreign, sc, match="thesis.tex")
    check_out_folder(foreign, sc, overwrite=True)
    assert (foreign / "thesis.tex").read_text() == "mine"             # overwrite allows, deletes nothing
    done = tmp_path / "done"
    done.mkdir()
    (done / "result.json").write_text(json.dumps({"scene": other.to_dict()}))
    _refused(done, sc, match="another scene")
    check_out_folder(done, other)
    check_out_folder(done, sc, overwrite=True)
    for name, word in (("checkpoint.npz", "stopped run"), ("checkpoint.pkl", "older refsim")):
        stopped = tmp_path / name
        stopped.mkdir()
        (stopped / name).write_bytes(b"")
        assert name in RUN_FILES
        _refused(stopped, sc, match=word)
        check_out_folder(stopped, sc, overwrite=True)
