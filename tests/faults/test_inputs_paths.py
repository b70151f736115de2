"""Output paths of the wrong kind or in an unwritable folder are refused before anything is written."""

from __future__ import annotations

import os

import pytest
from faults_support import unwritable_dir

from absorber_ros.errors import AbsorberError
from absorber_ros.paths import OutputPathError, check_output_dir, check_output_file


def test_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputPathError, match=r"`--out .*f`: is an existing file"):
        check_output_dir(f, "--out")
    assert f.read_text() == "x"


def test_dir_under_a_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputPathError, match="is a file, so no folder can be created"):
        check_output_dir(f / "sub" / "deeper", "--out")


def test_unwritable_dir_is_refused_existing_and_missing(tmp_path):
    ro = unwritable_dir(tmp_path)
    with pytest.raises(OutputPathError, match="not writable"):
        check_output_dir(ro, "--out")
    with pytest.raises(OutputPathError, match="not writable"):
        check_output_dir(ro / "new", "--out")
    with pytest.raises(OutputPathError, match="not writable"):
        check_output_file(ro / "x.csv", "--trace")


def test_file_that_is_a_folder_is_refused(tmp_path):
    with pytest.raises(OutputPathError, match="is a folder; give a file name"):
        check_output_file(tmp_path, "--trace")


def test_file_onto_its_input_is_refused(tmp_path):
    src = tmp_path / "in.mcap"
    src.write_bytes(b"data")
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    hard = tmp_path / "hard.mcap"
    os.link(src, hard)
    for same in (src, tmp_path / "." / "in.mcap", link, hard):
        with pytest.raises(OutputPathError, match="is the input file"):
            check_output_file(same, "--recover", distinct_from=src)
    assert src.read_bytes() == b"data"


def test_good_paths_pass_and_create_nothing(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b", "--out") == tmp_path / "a" / "b"
    assert check_output_file(tmp_path / "c" / "t.csv", "--trace") == tmp_path / "c" / "t.csv"
    existing = tmp_path / "old.csv"
    existing.write_text("old")
    check_output_file(existing, "--trace")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]
    assert existing.read_text() == "old"
    assert issubclass(OutputPathError, AbsorberError)
