"""What the commands print never contradicts itself: an incomplete run is not also `complete True`, and a replay's
first difference names what differs (a stage with the same command is not "command 0 -> 0 mm²")."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import scenario
from test_recording_support import write_sim_recording

from absorber_ros.cli import main


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("outputs") / "run.mcap"
    write_sim_recording(path, scenario("noisy"), "assumed_kinematics")
    return path


def test_an_incomplete_run_is_not_also_complete(recorded: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recorded.read_bytes()[: recorded.stat().st_size // 2])
    assert main(["analyze", str(cut)]) == 3
    out = capsys.readouterr().out
    assert "INCOMPLETE RUN" in out
    assert re.search(r"^\s*complete\s+False$", out, re.M) and not re.search(r"^\s*complete\s+True$", out, re.M), out
    assert main(["analyze", str(recorded)]) == 0
    whole = capsys.readouterr().out
    assert re.search(r"^\s*complete\s+True$", whole, re.M) and "INCOMPLETE" not in whole


@pytest.mark.parametrize("controller", ["two_stage", "constant_valve", "aia"])
def test_a_first_difference_names_what_differs(recorded: Path, controller: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(recorded), "--controller", controller]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "first difference" in x)
    m = re.search(r"command (\S+) -> (\S+) mm²", line)
    if m:
        assert m.group(1) != m.group(2), line  # two commands shown alike would say nothing
    else:
        s = re.search(r"stage (\S+) -> (\S+), the same command", line)
        assert s and s.group(1) != s.group(2), line
