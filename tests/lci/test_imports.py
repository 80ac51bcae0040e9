"""What an LCI process loads: it decides with a copy of its policy (policy_service/model.py), in numpy,
without scikit-learn or scipy (~50 MB more per LCI, 100 LCIs in a 100-robot fleet)."""

import subprocess
import sys


def test_the_lci_and_the_robot_load_no_scikit_learn_scipy_or_matplotlib():
    code = (
        "import sys, lci.node, sim.robot_node; "
        "print(sorted(m for m in ('sklearn', 'scipy', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
