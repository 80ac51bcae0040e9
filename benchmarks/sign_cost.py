"""The CPU one message's signature costs its sender and each receiver (issue 26), by scheme:

- ``hmac-token``: the issue-17 scheme, HMAC-SHA256(session token, key, payload), one MAC per message;
- ``mac-vector``: the issue-26 scheme (fleet/bus/trust.py): a header and one 16-byte HMAC-SHA256 per
  member of the roster (the sender's work grows with the fleet, a receiver checks one);
- ``ed25519``: a signature per message with the role's private key, checked with its public key
  (the ``cryptography`` package, if it can be imported).

CPU time of this thread (``time.thread_time``), so a machine shared with other work distorts it less
than wall time; still, compare the schemes within one run. Prints markdown.

    .venv/bin/python benchmarks/sign_cost.py [--robots 7 30 100] [--n 20000]
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet.bus.trust import Keyring, Signer, session_roster  # noqa: E402


def per_call(f, n: int) -> float:
    f()
    t0 = time.thread_time()
    for _ in range(n):
        f()
    return (time.thread_time() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, nargs="*", default=[7, 30, 100])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--size", type=int, default=600, help="payload bytes (a pose ~200, a state ~600, a tick ~2000)")
    a = ap.parse_args()
    key = "flexmlfd/beacon/robot/robot3/state/private"
    payload = os.urandom(a.size)
    print(f"payload {a.size} B, load {os.getloadavg()[0]:.1f}; us of CPU per message (thread time)\n")
    print("| scheme | roster | sign (sender, per put) | check (per receiver) | attachment bytes |")
    print("|---|---|---|---|---|")
    tick = "flexmlfd/beacon/clock"
    tok = b"0123456789abcdef0123456789abcdef"
    msg = key.encode() + b"\0" + payload
    sig = hmac.new(tok, msg, hashlib.sha256).digest()
    sign_t = per_call(lambda: hmac.new(tok, msg, hashlib.sha256).digest(), a.n)
    check_t = per_call(lambda: hmac.compare_digest(hmac.new(tok, msg, hashlib.sha256).digest(), sig), a.n)
    print(f"| hmac-token (issue 17) | any | {sign_t:.1f} | {check_t:.1f} | 32 |")
    for robots in a.robots:
        roster = session_roster([f"robot{i + 1}" for i in range(robots)])
        sender = Signer(Keyring.derive("secret", roster, "robot/robot3"))
        receiver = Signer(Keyring.derive("secret", roster, "lci/robot3"))
        att = sender.put(key, payload)
        assert receiver.verify(b"P", key, payload, att)[0] is None
        s = per_call(lambda s=sender: s.put(key, payload), max(200, a.n // 10))
        c = per_call(lambda r=receiver, at=att: r.verify(b"P", key, payload, at), a.n)
        clock = Signer(Keyring.derive("secret", roster, "clock/main"))
        everyone = per_call(lambda c=clock: c.put(tick, payload), max(200, a.n // len(roster)))
        print(
            f"| mac-vector (issue 26) | {len(roster)} members ({robots} robots) | {s:.1f} (a private state: 2 "
            f"MACs); {everyone:.1f} (a clock tick: {len(roster)} MACs) | {c:.1f} | {len(att)} |"
        )
    try:
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    except ImportError:
        print("| ed25519 | any | (cryptography not installed) | | 64 |")
        return
    sk = Ed25519PrivateKey.generate()
    pk = sk.public_key()
    sig = sk.sign(msg)
    n = max(500, a.n // 10)
    print(
        f"| ed25519 (cryptography) | any | {per_call(lambda: sk.sign(msg), n):.1f} | "
        f"{per_call(lambda: pk.verify(sig, msg), n):.1f} | 64 |"
    )


if __name__ == "__main__":
    main()
