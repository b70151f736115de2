"""Bad scenario files exit 2 naming the file and the key, never a traceback or a hang."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT
from faults_support import cli

from absorber_ros.errors import ScenarioError
from absorber_ros.scenario_file import MAX_YAML_NODES, load_scenario

BOMB = "base: default\n" + "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 10))


def sim(scenario: Path | str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--scenario", str(scenario)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=60)


def write(p: Path, text: str | bytes) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def cases(tmp: Path) -> dict[str, tuple[Path, str, str]]:
    """name -> (file given to --scenario, file the message must name, text it must contain)."""
    a = write(tmp / "cyc" / "a.yaml", "base: b.yaml\nimpact: {mass: 4.0}\n")
    b = write(tmp / "cyc" / "b.yaml", "base: a.yaml\n")
    latin = write(tmp / "latin.yaml", "base: default\n# r\xe9glage\nimpact: {mass: 4.0}\n".encode("latin-1"))
    dup = write(tmp / "dup.yaml", "base: default\nimpact:\n  mass: 4.0\n  velocity: 3.0\n  mass: 6.0\n")
    bomb = write(tmp / "bomb.yaml", BOMB)
    (tmp / "folder.yaml").mkdir()
    empty = write(tmp / "empty.yaml", "base:\nimpact: {mass: 4.0}\n")
    inner = write(tmp / "deep" / "inner.yaml", "base: ../folder.yaml\n")
    return {
        "cycle": (a, str(b), "`base`: in " + str(b) + ": `base` makes a cycle"),
        "non_utf8": (latin, str(latin), "is not UTF-8 text (byte 17, line 2"),
        "duplicate": (dup, str(dup), "`impact.mass`: " + str(dup) + ": duplicate key (line 3 and line 5)"),
        "alias_bomb": (bomb, str(bomb), f"more than {MAX_YAML_NODES} values once its aliases"),
        "folder": (tmp / "folder.yaml", "folder.yaml", "`scenario`: 'folder.yaml' is a folder, not a scenario file"),
        "folder_as_base": (inner, str(inner), "is a folder, not a scenario file"),
        "empty_base": (empty, str(empty), "`base`: in " + str(empty) + ": is empty"),
    }


@pytest.mark.parametrize("case", ["cycle", "non_utf8", "duplicate", "alias_bomb", "folder", "folder_as_base",
                                  "empty_base"])
def test_bad_scenario_file_exits_2_naming_file_and_key(tmp_path, case, capsys, monkeypatch):
    given, named, text = cases(tmp_path)[case]
    monkeypatch.chdir(tmp_path)
    rc, out, err = cli(capsys, "sim", "--scenario", given.name if case == "folder" else str(given))
    assert rc == 2 and out == "", (rc, err[-2000:])
    assert named in err and text in err, err


@pytest.mark.parametrize("case", ["cycle", "alias_bomb"])
def test_bad_scenario_file_in_a_real_process(tmp_path, case):
    given, named, text = cases(tmp_path)[case]
    r = sim(given, tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    assert named in r.stderr and text in r.stderr, r.stderr


def test_alias_bomb_is_refused_in_process_without_building_it(tmp_path):
    bomb = write(tmp_path / "bomb.yaml", BOMB)
    with pytest.raises(ScenarioError, match="alias bomb"):
        load_scenario(str(bomb))
    ok = write(tmp_path / "ok.yaml", "base: default\nx: &m 4.0\n")
    with pytest.raises(ScenarioError, match="`x`: unknown key"):
        load_scenario(str(ok))
    fine = write(tmp_path / "fine.yaml", "base: default\nimpact: &i {mass: 4.0}\nsecond_copy: *i\n")
    with pytest.raises(ScenarioError, match="`second_copy`: unknown key"):
        load_scenario(str(fine))


def test_recursive_alias_is_refused(tmp_path):
    rec = write(tmp_path / "rec.yaml", "base: default\nimpact: &i {pulses: *i}\n")
    with pytest.raises(ScenarioError, match="alias refers to a node containing itself"):
        load_scenario(str(rec))


def test_base_is_relative_to_the_including_file_not_the_cwd(tmp_path):
    write(tmp_path / "lib" / "heavy.yaml", "base: default\nimpact: {mass: 7.0}\n")
    top = write(tmp_path / "lib" / "sub" / "run.yaml", "base: ../heavy.yaml\nimpact: {velocity: 3.0}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    write(elsewhere / "heavy.yaml", "base: default\nimpact: {mass: 1.0}\n")  # a decoy next to the cwd
    old = Path.cwd()
    try:
        for cwd in (elsewhere, tmp_path, top.parent):
            os.chdir(cwd)
            s = load_scenario(str(top))
            assert (s.impact.mass, s.impact.velocity) == (7.0, 3.0)
    finally:
        os.chdir(old)


def test_good_files_still_load(tmp_path):
    write(tmp_path / "b.yaml", "\ufeffbase: elastic\nimpact: {mass: 4.0}\n")
    s = load_scenario(str(write(tmp_path / "a.yaml", "base: b.yaml\n")))
    assert s.impact.mass == 4.0 and s.disturbance.stiffness == load_scenario("elastic").disturbance.stiffness
