"""The CLI's conventions (issue 18): one name per concept across commands, refused bad values."""
import pytest

from fleet.cli import build_parser


def test_topics_and_clock_mean_the_same_thing_in_every_command():
    p = build_parser()
    assert p.parse_args(["record", "beacon_homing", "--out", "x.mcap", "--topics", "a/**"]).topics == ["a/**"]
    assert p.parse_args(["record", "beacon_homing", "--out", "x.mcap", "--keys", "a/**"]).topics == ["a/**"]
    assert p.parse_args(["log", "cat", "x.mcap", "--topics", "a/**"]).topics == ["a/**"]
    assert p.parse_args(["log", "replay", "x.mcap", "--clock", "sim", "-r", "2", "-l"]).clock == "sim"
    assert p.parse_args(["run", "beacon_homing", "--clock", "sim"]).clock == "sim"  # = lockstep
    assert p.parse_args(["run", "beacon_homing", "--clock", "wall"]).clock == "wall"


def test_a_bad_log_level_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--log-level", "bogus", "log", "info", "x.mcap"])
    assert exc.value.code == 2 and "bogus" in capsys.readouterr().err


def test_every_argument_of_every_command_has_help():
    import argparse

    missing = []

    def walk(parser, path):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    walk(sub, path + [name])
            elif not isinstance(a, argparse._HelpAction) and not a.help:
                missing.append(" ".join(path + [a.dest]))

    walk(build_parser(), ["flexmlfd"])
    assert missing == []
