"""The output folder transaction (fvsolver.io.outdir): files appear complete or not at all,
the manifest lists exactly what the folder holds of fvsolver's, a folder of someone else's
is refused, and what a manifest names outside the folder is never removed."""

import json

import pytest

from fvsolver.errors import CaseError
from fvsolver.io.outdir import MANIFEST, STAGING_PREFIX, OutputFolder, case_hash

CASE = {"name": "t", "flow": {"mean_speed": 1e-3, "workers": 2}, "solver": {"backend": "scipy"}}


def _writer(names):
    def write(staging):
        out = []
        for n in names:
            p = staging / n
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(n)
            out.append(p)
        return out
    return write


def _manifest(folder):
    return json.loads((folder / MANIFEST).read_text())


def test_publish_lists_what_it_wrote_and_removes_what_the_last_run_wrote_and_this_did_not(
        tmp_path):
    out = tmp_path / "run"
    paths = OutputFolder(out).publish(CASE, _writer(["a.json", "fields/b.vti"]))
    assert [p.name for p in paths] == ["a.json", "b.vti", MANIFEST]
    m = _manifest(out)
    assert m["files"] == ["a.json", "fields/b.vti"] and m["case_hash"] == case_hash(CASE)
    OutputFolder(out).publish(CASE, _writer(["a.json"]))
    assert _manifest(out)["files"] == ["a.json"]
    assert not (out / "fields").exists()  # the emptied folder goes with its file
    assert not list(out.glob(STAGING_PREFIX + "*"))


def test_a_failed_write_leaves_the_previous_complete_set(tmp_path):
    out = tmp_path / "run"
    OutputFolder(out).publish(CASE, _writer(["a.json"]))

    def broken(staging):
        (staging / "a.json").write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        OutputFolder(out).publish(CASE, broken)
    assert (out / "a.json").read_text() == "a.json"
    assert _manifest(out)["files"] == ["a.json"]
    assert not list(out.glob(STAGING_PREFIX + "*"))


def test_a_folder_of_foreign_files_is_refused_unless_forced_and_they_are_kept(tmp_path):
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(CaseError, match="--out") as err:
        OutputFolder(out)
    assert "notes.txt" in str(err.value)
    OutputFolder(out, force=True).publish(CASE, _writer(["a.json"]))
    OutputFolder(out, force=True).publish(CASE, _writer(["b.json"]))
    assert (out / "notes.txt").read_text() == "mine"
    assert not (out / "a.json").exists() and (out / "b.json").exists()


@pytest.mark.parametrize("escape", ["../victim.txt", "sub/../../victim.txt", "ABS"])
def test_a_manifest_naming_files_outside_the_folder_removes_none_of_them(tmp_path, escape):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "run"
    OutputFolder(out).publish(CASE, _writer(["a.json"]))
    m = _manifest(out)
    m["files"].append(str(victim) if escape == "ABS" else escape)
    (out / MANIFEST).write_text(json.dumps(m))
    OutputFolder(out).publish(CASE, _writer(["a.json"]))
    assert victim.read_text() == "keep me"


def test_an_unusable_folder_is_refused_before_anything_is_written(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(CaseError, match="not a folder"):
        OutputFolder(f)
    with pytest.raises(CaseError, match="is a file"):
        OutputFolder(f / "below")


def test_the_hash_is_the_physics_only():
    other = {**CASE, "flow": {"mean_speed": 1e-3, "workers": 1},
             "solver": {"backend": "petsc"}}
    assert case_hash(other) == case_hash(CASE)
    assert case_hash({**CASE, "flow": {"mean_speed": 2e-3, "workers": 2}}) != case_hash(CASE)
