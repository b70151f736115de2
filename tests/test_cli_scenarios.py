"""`absorber scenarios` lists every shipped scenario with its description, from scenarios/ itself."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from absorber_ros.cli import main

ROOT = Path(__file__).resolve().parent.parent


def test_every_shipped_scenario_is_listed_with_its_description(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = sorted(p.stem for p in (ROOT / "scenarios").glob("*.yaml"))
    assert [line.split()[0] for line in lines] == names and len(names) >= 6
    noisy = next(line for line in lines if line.startswith("noisy "))
    assert "realistic sensors" in noisy  # the file's own `description:`


def test_the_json_list_names_each_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= {"default", "elastic", "viscous", "noisy", "realistic",
                                        "realistic_unknown_mass"}
    assert all(Path(r["file"]).is_file() and r["description"] for r in rows)


def test_a_bad_flag_is_refused_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["scenarios", "--nonesuch"])
    assert exc.value.code == 2 and "--nonesuch" in capsys.readouterr().err
