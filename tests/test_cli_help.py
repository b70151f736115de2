"""`absorber COMMAND --help` is a reference a person can use: every flag says what it does, numeric flags their
unit and default, and every subcommand shows examples that parse with its own flags."""

from __future__ import annotations

import argparse
import re
import shlex

import pytest

from absorber_ros.cli import EXAMPLES, build_parser

UNIT = re.compile(r"\b(s|seconds|ms|µs|bytes|Hz|kg|runs|processes|steps|S)\b|m²|m/s|°C|factor|priority|"
                  r"per wall second|\d+-\d+")
"""What tells a numeric flag's unit (or that it is a count, a factor or a range of ids)."""


def subcommands() -> dict[str, argparse.ArgumentParser]:
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_every_subcommand_has_examples_that_parse(name: str) -> None:
    sp = subcommands()[name]
    examples = EXAMPLES.get(name, ())
    assert len(examples) >= 2, f"absorber {name}: give it two or three examples in cli.EXAMPLES"
    text = sp.format_help()
    for ex in examples:
        assert f"  {ex}" in text
        argv = shlex.split(ex)
        assert argv[:2] == ["absorber", name]
        build_parser().parse_args(argv[1:])  # an example with a flag the command lacks fails here


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_every_flag_has_help_with_its_unit_and_default(name: str) -> None:
    sp = subcommands()[name]
    text = sp.format_help()
    for a in sp._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        flag = "/".join(a.option_strings) or a.dest
        assert a.help and a.help.strip(), f"absorber {name} {flag}: no help text"
        if a.type in (int, float) or isinstance(a.default, (int, float)) and not isinstance(a.default, bool):
            assert UNIT.search(a.help), f"absorber {name} {flag}: say its unit: {a.help!r}"
            shown = " ".join(text.split())
            assert a.default is None or "default" in a.help or f"(default: {a.default})" in shown, \
                f"absorber {name} {flag}: say its default"


def test_a_flag_with_a_default_shows_it_once() -> None:
    text = " ".join(subcommands()["run"].format_help().split())
    assert "(default: 10.0)" in text and text.count("(default: 10.0)") == 1  # --abort-after
    assert "--json print one JSON object (default" not in text  # a switch's False is not worth saying


def test_compare_says_which_strategies_it_runs_and_all_runs_every_one(capsys: pytest.CaptureFixture[str]) -> None:
    from absorber_ros.cli import main
    from absorber_ros.commands.compare import default_set
    from absorber_ros.control import controller_names

    text = " ".join(subcommands()["compare"].format_help().split())
    assert ", ".join(default_set()) in text and "every strategy" not in text
    assert main(["compare", "--controllers", "all", "--json", "--set", "control.step=5e-4"]) == 0
    import json

    ran = set(json.loads(capsys.readouterr().out)["runs"])
    assert ran == set(controller_names()) - set(controller_names("reference")) and len(ran) > len(default_set())
