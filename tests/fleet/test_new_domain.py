"""A domain of one's own, from the outside (issue 24): ``flexmlfd new-domain`` writes a package, pip
installs it (out of this tree, into a folder of its own), and then, with nothing of it in flexmlfd:
``flexmlfd domains`` lists it from its package, the conformance test of every installed domain runs
over it, its own tests pass, and ``flexmlfd run NAME --robots 2`` learns."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent

pytestmark = pytest.mark.integration


def sh(args, env, cwd, timeout=600):
    r = subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)
    assert r.returncode == 0, f"{args}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """light_seeking, written by new-domain and installed into a site folder of its own (not the venv)."""
    tmp = tmp_path_factory.mktemp("own-domain")
    pkg, site = tmp / "light-seeking", tmp / "site"
    out = sh([str(BIN / "flexmlfd"), "new-domain", "light_seeking", "--out", str(pkg)], os.environ, tmp)
    assert "pip install -e" in out
    sh([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(pkg)], os.environ, tmp)
    env = {**os.environ, "PYTHONPATH": str(site)}
    return tmp, pkg, env


def test_flexmlfd_lists_it_from_its_package(installed):
    tmp, _, env = installed
    out = sh([str(BIN / "flexmlfd"), "domains", "--check"], env, tmp)
    assert "light_seeking    from light-seeking 0.1.0 (light_seeking:DOMAIN)" in out
    assert "config light_seeking:" in out and "FAILS" not in out


def test_the_conformance_test_runs_over_it_and_its_own_tests_pass(installed):
    tmp, pkg, env = installed
    out = sh(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "light_seeking", "--rootdir", str(ROOT)]
        + [str(ROOT / "tests" / "sim" / "test_domain_conformance.py")],
        {**env, "PYTHONPATH": f"{env['PYTHONPATH']}{os.pathsep}{ROOT}"},
        ROOT,
    )
    assert " passed" in out and "failed" not in out and "light_seeking" not in out.split("passed")[-1]
    sh([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(pkg / "tests")], env, pkg)


def test_it_learns_with_two_robots(installed):
    tmp, _, env = installed
    out = tmp / "run"
    sh([str(BIN / "flexmlfd"), "run", "light_seeking", "--robots", "2", "--out", str(out), "-q"], env, tmp)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["learned"] is True and summary["robots"] == 2
    assert sorted(p.name for p in (out / "logs").glob("*.mcap")) == ["robot1.mcap", "robot2.mcap"]
