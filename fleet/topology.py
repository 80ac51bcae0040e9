"""Which processes a fleet has: one list, read by the launcher (``flexmlfd run``), the compose file, the
router's ACL and the clock's wait before tick 0.

Plain data and pure functions of the config (nothing here opens a session or starts a process):

    >>> [(p.role, p.ident) for p in processes(cfg)]          # 2 robots, simulated teacher
    [('policy', 'service'), ('robot', 'robot1'), ('robot', 'robot2'), ('lci', 'robot1'), ('lci', 'robot2'),
     ('teacher', 'sim'), ('clock', 'main')]

The order is the start order: the policy service, the robots, their LCIs, the teacher (simulated) and/or
the GUI (asked for, or a human teacher), the session recorder (asked for), the clock last. How each
deployment starts and restarts a process (a child process, a container) is the deployment's business.
"""

from __future__ import annotations

from dataclasses import dataclass

# the liveliness ids of the roles that are one of a kind (a robot's and its LCI's id is the robot's)
POLICY_ID = "service"  # the policy service
SIM_TEACHER_ID = "sim"  # the simulated teacher
MAIN_ID = "main"  # the clock, the GUI, the launcher; the session recorder under compose
SESSION_ID = "session"  # the session recorder under `flexmlfd run` (`flexmlfd record --id`'s default)

Peer = tuple[str, str]  # (liveliness role, id): fleet.bus.keys.Keys.alive(role, id)


@dataclass(frozen=True)
class Process:
    """One process of a fleet.

    ``role``: the liveliness role it announces itself with (``fleet.bus.keys.ROLES``); ``ident``: its
    liveliness id; ``command``: the ``flexmlfd`` command that runs it; ``name``: its name as a service (the
    compose service, the router's user); ``waits_for``: the peers it waits for before its first tick;
    ``args``: more arguments of its command (a person's page of a team: it is that teacher, on its port)."""

    role: str
    ident: str
    command: str
    name: str
    waits_for: tuple[Peer, ...] = ()
    args: tuple[str, ...] = ()

    @property
    def id_args(self) -> list[str]:
        """``--id`` as its command is given it (the others use their command's default id), and ``args``."""
        return (["--id", self.ident] if self.role in ("robot", "lci", "teacher") else []) + list(self.args)


def teachers(cfg) -> list[Peer]:
    """Every teacher of a team as a peer, in rank order: teacher/<id> (a person's page of a team is
    role teacher too; the one person of a fleet without a team is the page gui/main)."""
    return [("teacher", t) for t in cfg.teacher_ids] if cfg.team or cfg.teacher.kind == "simulated" else []


def page_port(cfg, tid: str) -> int:
    """The port of person ``tid``'s page: its entry's ``port``, else gui.port + its place among the people
    (gui.port 0: any free port for each)."""
    for e in cfg.teacher_entries():
        if e.id == tid and e.port is not None:
            return e.port
    return cfg.gui.port + cfg.people.index(tid) if cfg.gui.port else 0


def clock_waits_for(cfg) -> list[Peer]:
    """The peers the clock waits for before tick 0, in the order it waits: the policy service, every
    robot, every LCI, then the simulated teacher (only when the teacher is simulated and the clock
    lockstep: a wall clock waits for no teacher)."""
    ids = cfg.robot_ids
    peers = [("policy", POLICY_ID), *(("robot", r) for r in ids), *(("lci", r) for r in ids)]
    if cfg.clock.mode == "lockstep":
        peers += [("teacher", t) for t in cfg.simulated_teachers]
    return peers


def processes(
    cfg, gui: bool = False, record: bool = False, recorder_id: str = SESSION_ID, teacher: str | None = None
) -> list[Process]:
    """Every process of the fleet ``cfg`` describes, in start order.

    ``gui``: the teacher's page too (always with a human teacher); ``record``: the session recorder too,
    under ``recorder_id`` (the clock then waits for it as well); ``teacher``: "simulated" or "human",
    by default ``cfg.teacher.kind``."""
    teacher = teacher or cfg.teacher.kind
    ids = cfg.robot_ids
    out = [Process("policy", POLICY_ID, "policy-service", "policy")]
    out += [Process("robot", r, "robot", r) for r in ids]
    out += [Process("lci", r, "lci", f"lci-{r}", waits_for=(("policy", POLICY_ID),)) for r in ids]
    if cfg.team:  # several teachers: each its own process, a simulated teacher or a person's page
        for e in cfg.teacher_entries():
            if e.kind == "simulated":
                out.append(Process("teacher", e.id, "teacher", f"teacher-{e.id}"))
            else:
                port = ("--port", str(page_port(cfg, e.id)))
                out.append(Process("teacher", e.id, "gui", f"gui-{e.id}", args=("--as-teacher", *port)))
        if gui:
            out.append(Process("gui", MAIN_ID, "gui", "gui"))
    else:
        if teacher == "simulated":
            out.append(Process("teacher", SIM_TEACHER_ID, "teacher", "teacher"))
        if gui or teacher == "human":
            out.append(Process("gui", MAIN_ID, "gui", "gui"))
    waits = clock_waits_for(cfg)
    if record:
        out.append(Process("recorder", recorder_id, "record", "recorder"))
        waits.append(("recorder", recorder_id))
    out.append(Process("clock", MAIN_ID, "clock", "clock", waits_for=tuple(waits)))
    return out
