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


def test_a_role_that_does_not_exit_after_its_main_returned_says_where_it_hangs_and_exits(tmp_path):
    """The exit watchdog of every role: a thread that keeps the interpreter from exiting (not a daemon)
    makes the process log every thread's stack and end with the role's own status."""
    import subprocess
    import sys

    code = (
        "import threading, time\n"
        "from fleet.cli import common\n"
        "threading.Thread(target=time.sleep, args=(60,), name='stuck-here').start()\n"
        "common.bounded_exit(0, after_s=0.5)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)  # not 60 s
    assert p.returncode == 0
    assert "after its main returned; every thread's stack follows" in p.stderr
    assert p.stderr.count("hread 0x") >= 2, p.stderr  # the main thread ("Current thread") and the one it waits for


def test_a_role_whose_interpreter_would_hang_in_its_finalization_exits_with_its_status():
    """A role never enters the interpreter's finalization (where Zenoh's runtime and Python's teardown
    can deadlock): what runs there (here an atexit handler that would take 60 s) does not run."""
    import subprocess
    import sys

    code = (
        "import atexit, time\n"
        "from fleet.cli import common\n"
        "atexit.register(time.sleep, 60)\n"
        "print('main done', flush=True)\n"
        "common.bounded_exit(4, after_s=0.5)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)  # not 60 s
    assert p.returncode == 4 and p.stdout == "main done\n"
    assert "every thread's stack" not in p.stderr  # nothing was stuck: no stacks


def test_a_role_whose_router_is_not_there_says_so_in_one_line(tmp_path):
    """A client role pointed at an endpoint with nothing behind it (its config does not say to wait)
    stops with status 3 and one line naming the endpoint, not a Zenoh traceback."""
    import subprocess
    import sys

    from fleet.bus.zconfig import free_port
    from tests.conftest import CONFIG

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "fleet.cli",
            "lci",
            str(CONFIG),
            "--id",
            "robot1",
            "--out",
            str(tmp_path),
            "--zenoh-mode",
            "client",
            "--zenoh-connect",
            endpoint,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 3, p.stderr
    assert "flexmlfd: the Zenoh session did not open: Unable to connect" in p.stderr and endpoint in p.stderr
    assert "Traceback" not in p.stderr
