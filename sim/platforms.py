"""The shipped robot platforms: what each can sense (features, with kind, type, range, unit and "not
seen" value) and which primitives its onboard controller runs. A task config picks among them, as the
paper's XML file does. Each shipped domain declares the ones it uses (fleet/domains/shipped.py); a
domain of your own may use these or declare its own (``fleet.domains.interface.Platform``)."""

from __future__ import annotations

from fleet.domains.interface import FeatureSpec, Platform

from .sensing import FAR_MM, FAR_RAD


def _beacon_features(n: int = 3, max_robots: int = 1000) -> tuple[FeatureSpec, ...]:
    out = []
    for b in range(1, n + 1):
        out.append(FeatureSpec(f"B{b}_d", "private", "real", 0.0, FAR_MM, unit="mm", absent=FAR_MM))
        out.append(FeatureSpec(f"B{b}_a", "private", "real", -FAR_RAD, FAR_RAD, unit="rad", absent=FAR_RAD))
    out.append(FeatureSpec("myBeaconID", "shared", "discrete", -1.0, float(n)))
    for b in range(1, n + 1):
        out.append(FeatureSpec(f"B{b}_nr", "calculated", "discrete", 0.0, float(max_robots)))
    for b in range(1, n + 1):
        out.append(FeatureSpec(f"B{b}_full", "calculated", "bool", 0.0, 1.0))
    return tuple(out)


WHEELED = Platform(
    name="wheeled",
    description="differential-drive disc robot with a forward camera (field of view 1.6 rad) that "
    "finds coloured beacons; velocity-controlled base moved by PyBullet physics",
    features=_beacon_features(),
    actions=("Forward", "Left", "Right", "Search", "Stop"),
)


def _f(name: str, kind: str, type_: str = "real", lo: float = 0.0, hi: float = 1.0, **more) -> FeatureSpec:
    return FeatureSpec(name, kind, type_, lo, hi, **more)


HUMANOID = Platform(
    name="humanoid",
    description="a QRIO-like humanoid: a tall slow body moved by PyBullet physics; its onboard controller "
    "runs scripted manipulation (pick a ball off its ramp, sort it into a bin, put it on the "
    "teammate's ramp), walking, gestures and talk, and explicit messages to teammates",
    features=(
        # ball sorting: the front ball of its ramp, its colour, and the queue states it told / was told
        _f("HaveBall", "private", "bool"),
        _f("BallColorR", "private"),
        _f("BallColorG", "private"),
        _f("BallColorB", "private"),
        _f("SentHaveBall", "shared", "bool"),
        _f("TeammateHaveBall", "calculated", "bool"),
        # playground: the bell, where it stands, whether it called its class, and who has come
        _f("Bell", "private", "bool"),
        _f("InOpenSpace", "private", "bool"),
        _f("CalledAIBOs", "shared", "bool"),
        _f("NumStudents", "calculated", "discrete", 0.0, 8.0),
    ),
    actions=(
        "Wait",
        "SortBallLeft",
        "SortBallRight",
        "PassBallRamp",
        "SendHaveBall",
        "Talk",
        "WalkToOpenSpace",
        "CallAIBOs",
        "LeadAIBOs",
    ),
)

QUADRUPED = Platform(
    name="quadruped",
    description="an AIBO-like small quadruped: a low body moved by PyBullet physics, a head camera that "
    "finds humanoids (its own teacher Q1, the other Q2), and a receiver for their calls",
    features=(
        _f("RecvdQRIOCall", "calculated", "bool"),
        _f("Q1d", "private", "real", 0.0, FAR_MM, unit="mm", absent=FAR_MM),
        _f("Q1a", "private", "real", -FAR_RAD, FAR_RAD, unit="rad", absent=FAR_RAD),
        _f("Q2d", "private", "real", 0.0, FAR_MM, unit="mm", absent=FAR_MM),
        _f("Q2a", "private", "real", -FAR_RAD, FAR_RAD, unit="rad", absent=FAR_RAD),
    ),
    actions=("Forward", "Left", "Right", "Stop", "Search", "Play"),
)
