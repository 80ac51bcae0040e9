"""Why does a robot keep asking? For one robot's demonstration log (OUT/logs/<robot>.mcap): at every
k-th record, fit the policy on the first k records (the policy service's own fit) and look at the next
demonstrations: was the state novel (nearest neighbour farther than tau_dist), unsure (confidence below
tau_conf of the predicted action), and did the policy already predict the teacher's action?

    .venv/bin/python benchmarks/why_requests.py runs/a/logs/robot3.mcap
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.config import parse_config
from lci.log import read_log
from policy_service.classifiers import make_classifier
from policy_service.model import params_of
from policy_service.policy import fit

path = sys.argv[1]
log = read_log(path)
cfg = parse_config(json.loads(log.metadata["config"]["json"]))
params = params_of(cfg)
recs = [r for _, r, _ in log.records if r.kind in ("demonstration", "correction")]
est = make_classifier(cfg.policy.classifier, cfg.policy.params)
out = []
for k in list(range(20, len(recs), max(1, len(recs) // 12))):
    pts = {f"p{i}": (r.state.vector, r.action) for i, r in enumerate(recs[:k])}
    m = fit(pts, k, params, est)
    nxt = [r for r in recs[k : k + 30] if r.kind == "demonstration"]
    if not nxt:
        continue
    Xn = params.normalise([r.state.vector for r in nxt])
    ans = m.query(Xn)
    novel = sum(1 for (a, c, nn, ok) in ans if nn > m.tau_dist)
    unsure = sum(1 for (a, c, nn, ok), r in zip(ans, nxt) if c < m.tau_conf.get(a, 1.0))
    right = sum(1 for (a, c, nn, ok), r in zip(ans, nxt) if a == r.action)
    print(
        f"k={k:4d} tau_dist={m.tau_dist:.4f} tau_conf={ {a: round(v, 2) for a, v in m.tau_conf.items()} } "
        f"next {len(nxt)} demos: novel {novel} unsure {unsure} predicted-right {right}"
    )
