"""One run of an experiment, as its own OS process: ``python -m fleet.experiments.worker SPEC.json DIR``.

Calls ``fleet.launch.launcher.run`` (which starts the fleet's processes) into DIR, then judges the learned policies
on fresh episodes (``runner.evaluation``: DIR/evaluation.json); exits 0 once DIR/summary.json is written
(learned or not), 3 if the run failed.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from fleet.config import ConfigError
from fleet.experiments.runner import RunSpec, evaluation, extras
from fleet.launch.launcher import run


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    spec = RunSpec.from_json(Path(argv[0]).read_text())
    out = Path(argv[1])
    try:
        s = run(spec.config, str(out), spec.overrides())
    except (ConfigError, RuntimeError) as exc:
        print(f"run failed: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        return 130
    extras(out)
    ev = evaluation(out, spec)
    print(
        f"{spec.name}: learned={s['learned']} demonstrations={s['demonstrations_total']} "
        f"training={s['training_time_s']:.0f} s wall={s['wall_time_s']:.0f} s; fresh episodes: "
        f"{100 * ev['success_rate']:.0f} % completed, {100 * ev['agreement']:.1f} % of steps acceptable"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
