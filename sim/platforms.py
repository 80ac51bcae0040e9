"""Robot platforms: what each can sense (features, with kind and range) and which primitives its
onboard controller runs. A task config picks among these, as the paper's XML file does."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OfferedFeature:
    name: str
    kind: str  # private | shared | calculated
    type: str  # real | discrete | bool
    min: float
    max: float


@dataclass(frozen=True)
class Platform:
    name: str
    description: str
    features: tuple[OfferedFeature, ...]
    actions: tuple[str, ...]

    def feature(self, name: str) -> OfferedFeature | None:
        return next((f for f in self.features if f.name == name), None)


def _beacon_features(n: int = 3, max_robots: int = 1000) -> tuple[OfferedFeature, ...]:
    out = []
    for b in range(1, n + 1):
        out.append(OfferedFeature(f"B{b}_d", "private", "real", 0.0, 4000.0))
        out.append(OfferedFeature(f"B{b}_a", "private", "real", -1.8, 1.8))
    out.append(OfferedFeature("myBeaconID", "shared", "discrete", -1.0, float(n)))
    for b in range(1, n + 1):
        out.append(OfferedFeature(f"B{b}_nr", "calculated", "discrete", 0.0, float(max_robots)))
    for b in range(1, n + 1):
        out.append(OfferedFeature(f"B{b}_full", "calculated", "bool", 0.0, 1.0))
    return tuple(out)


WHEELED = Platform(
    name="wheeled",
    description="differential-drive disc robot with a forward camera (field of view 1.6 rad) that "
    "finds coloured beacons; velocity-controlled base moved by PyBullet physics",
    features=_beacon_features(),
    actions=("Forward", "Left", "Right", "Search", "Stop"),
)


def _f(name: str, kind: str, type_: str = "real", lo: float = 0.0, hi: float = 1.0) -> OfferedFeature:
    return OfferedFeature(name, kind, type_, lo, hi)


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
        _f("Q1d", "private", "real", 0.0, 4000.0),
        _f("Q1a", "private", "real", -1.8, 1.8),
        _f("Q2d", "private", "real", 0.0, 4000.0),
        _f("Q2a", "private", "real", -1.8, 1.8),
    ),
    actions=("Forward", "Left", "Right", "Stop", "Search", "Play"),
)

PLATFORMS: dict[str, Platform] = {p.name: p for p in (WHEELED, HUMANOID, QUADRUPED)}


def check_against_platform(cfg) -> None:
    """Every configured feature and action must be one the robots' platforms offer, with the kind the
    platform gives it; raises ValueError naming the robot, the platform and the feature."""
    for r in cfg.robot_entries():
        plat = PLATFORMS.get(r.platform)
        if plat is None:
            raise ValueError(
                f"robots: robot {r.id!r} platform = {r.platform!r}: unknown platform; choose from {sorted(PLATFORMS)}"
            )
        mine = cfg.for_robot(r.id)
        for f in mine.features:
            offered = plat.feature(f.name)
            if offered is None:
                raise ValueError(
                    f"features: {f.name!r} is not offered by platform {plat.name!r} "
                    f"(robot {r.id!r}); it offers {[o.name for o in plat.features]}"
                )
            if offered.kind != f.kind:
                raise ValueError(
                    f"features: {f.name!r} kind = {f.kind!r}, but platform {plat.name!r} makes it {offered.kind!r}"
                )
        for a in mine.actions:
            if a not in plat.actions:
                raise ValueError(
                    f"actions: {a!r} is not a primitive of platform {plat.name!r} "
                    f"(robot {r.id!r}); it runs {list(plat.actions)}"
                )
