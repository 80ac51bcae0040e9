"""Playground (Chernova & Veloso's flexMLfD domain with humanoid teachers and quadruped students),
the teacher's rules as pure functions.

Humanoid (QRIO): no bell -> Talk; bell, not yet called: not InOpenSpace -> WalkToOpenSpace, else
CallAIBOs; called: NumStudents < class size -> Wait, NumStudents = class size -> LeadAIBOs (also while
leading: a student falling behind the follow radius makes it wait again).
Quadruped (AIBO): not called (RecvdQRIOCall) -> Play; called: its own humanoid Q1 not in view -> Search;
|Q1a| > align -> turn towards it; Q1d > stop distance -> Forward; else Stop.
An episode ends when every humanoid's world reports ``led_out`` (it reached its exit with all its class
within the follow radius).

The labels are crisp functions of the robot's features (booleans, a count, thresholds on a noisy
angle and distance); a tolerance band around the two thresholds only lets nearby autonomous choices
pass without a correction, it never changes what the teacher demonstrates.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

FAR_MM = 4000.0
HUMANOID_ACTIONS = ("Talk", "WalkToOpenSpace", "CallAIBOs", "Wait", "LeadAIBOs")
QUADRUPED_ACTIONS = ("Forward", "Left", "Right", "Stop", "Search", "Play")
HUMANOID_FEATURES = ("Bell", "InOpenSpace", "CalledAIBOs", "NumStudents")
QUADRUPED_FEATURES = ("RecvdQRIOCall", "Q1d", "Q1a")


@dataclass(frozen=True)
class Ctx:
    role: str | None = None  # "humanoid" | "quadruped" for one robot (for_robot); None: by its features
    class_size: int = 2  # a humanoid's students
    humanoids: tuple[str, ...] = ()
    roles: dict = field(default_factory=dict)  # rid -> (platform, class size)
    align_rad: float = 0.35  # |Q1a| above this: turn towards the humanoid (wide enough that the Forward
    # strip between Left and Right is not thin against the classifier's kernel)
    align_tolerance_rad: float = 0.08  # corrections only: near the alignment threshold both pass
    stop_mm: float = 700.0  # Q1d at or below this: stop (centre to centre; bodies touch at 320)
    stop_tolerance_mm: float = 60.0  # corrections only: near the stop distance both pass


def default_classes(ids: list[str], platforms: list[str]) -> dict[str, list[str]]:
    """The world's default (sim/playground_parts.make_classes): humanoids in config order take the
    quadrupeds in order, as evenly as they go."""
    hums = [r for r, p in zip(ids, platforms) if p == "humanoid"]
    quads = [r for r, p in zip(ids, platforms) if p == "quadruped"]
    out: dict[str, list[str]] = {h: [] for h in hums}
    if hums:
        per = -(-len(quads) // len(hums))
        for i, q in enumerate(quads):
            out[hums[min(i // per, len(hums) - 1)]].append(q)
    return out


def humanoid_rule(f: dict, class_size: int) -> str:
    if f.get("Bell", 0.0) < 0.5:
        return "Talk"
    if f.get("CalledAIBOs", 0.0) < 0.5:
        return "CallAIBOs" if f.get("InOpenSpace", 0.0) >= 0.5 else "WalkToOpenSpace"
    return "LeadAIBOs" if round(f.get("NumStudents", 0.0)) >= class_size else "Wait"


def quadruped_rule(f: dict, ctx: Ctx) -> tuple[str, frozenset[str]]:
    if f.get("RecvdQRIOCall", 0.0) < 0.5:
        return "Play", frozenset({"Play"})
    d, a = f.get("Q1d", FAR_MM), f.get("Q1a", 1.8)
    if d >= FAR_MM - 0.5:
        return "Search", frozenset({"Search"})
    side = "Left" if a > 0 else "Right"
    if abs(a) > ctx.align_rad:
        best = side
    else:
        best = "Forward" if d > ctx.stop_mm else "Stop"
    ok = {best}
    near_align = abs(abs(a) - ctx.align_rad) <= ctx.align_tolerance_rad
    near_stop = abs(d - ctx.stop_mm) <= ctx.stop_tolerance_mm
    if near_align:
        ok |= {side, "Forward" if d > ctx.stop_mm else "Stop"}
    if near_stop and abs(a) <= ctx.align_rad + ctx.align_tolerance_rad:
        ok |= {"Forward", "Stop"}
    return best, frozenset(ok)


def oracle(f: dict, ctx: Ctx) -> tuple[str, frozenset[str]]:
    role = ctx.role or ("humanoid" if "Bell" in f else "quadruped")
    if role == "humanoid":
        best = humanoid_rule(f, ctx.class_size)
        return best, frozenset({best})
    return quadruped_rule(f, ctx)


def episode_done(by_robot: dict[str, dict], ctx: Ctx) -> bool:
    """Every humanoid's world reports that it led its whole class out."""
    hums = (
        [r for r in ctx.humanoids if r in by_robot]
        if ctx.humanoids
        else [r for r, f in by_robot.items() if "led_out" in (f.get("world") or {})]
    )
    return (
        bool(hums)
        and len(hums) == len(ctx.humanoids or hums)
        and all((by_robot[r].get("world") or {}).get("led_out", 0.0) >= 0.5 for r in hums)
    )


class Playground:
    name = "playground"
    uses_world_facts = True

    def context(self, cfg) -> Ctx:
        ents = cfg.robot_entries()
        ids, plats = [e.id for e in ents], [e.platform for e in ents]
        given = cfg.world.get("classes")
        classes = {str(h): list(qs) for h, qs in given.items()} if given else default_classes(ids, plats)
        roles = {}
        for r, p in zip(ids, plats):
            roles[r] = (p, len(classes.get(r, [])))
        t = dict(cfg.task)
        known = set(Ctx.__dataclass_fields__) - {"role", "class_size", "humanoids", "roles"}
        bad = set(t) - known
        if bad:
            raise ValueError(f"task: unknown keys {sorted(bad)} for playground; known: {sorted(known)}")
        return Ctx(humanoids=tuple(r for r, p in zip(ids, plats) if p == "humanoid"), roles=roles, **t)

    def for_robot(self, ctx: Ctx, rid: str) -> Ctx:
        platform, size = ctx.roles.get(rid, (None, ctx.class_size))
        return replace(ctx, role=platform, class_size=size if platform == "humanoid" else ctx.class_size)

    def check_config(self, cfg) -> None:
        ctx = self.context(cfg)
        for rid in cfg.robot_ids:
            platform = ctx.roles[rid][0]
            mine = cfg.for_robot(rid)
            names, acts = set(mine.feature_names), set(mine.actions)
            if platform == "humanoid":
                need_f, need_a = HUMANOID_FEATURES, HUMANOID_ACTIONS
            elif platform == "quadruped":
                need_f, need_a = QUADRUPED_FEATURES, QUADRUPED_ACTIONS
            else:
                raise ValueError(
                    f"robots: robot {rid!r} platform = {platform!r}: the playground has humanoids and quadrupeds only"
                )
            missing = [n for n in need_f if n not in names]
            if missing:
                raise ValueError(f"features: playground robot {rid!r} ({platform}) needs {missing}")
            missing = [a for a in need_a if a not in acts]
            if missing:
                raise ValueError(f"actions: playground robot {rid!r} ({platform}) needs {missing}")
        if not ctx.humanoids:
            raise ValueError("robots: the playground needs at least one humanoid")

    oracle = staticmethod(oracle)
    episode_done = staticmethod(episode_done)
