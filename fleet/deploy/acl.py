"""Who may write what on a fleet's bus behind a router: Zenoh's own ``access_control`` block, built
from the key expressions of ``fleet.bus.keys`` (nobody writes a key by hand here either).

Pure functions on plain data: ``services(cfg, teacher)`` names every process of a fleet (from
``fleet.topology``), ``acl(cfg, services)`` gives the router's ``access_control`` JSON. The router
applies it to every message that crosses it (all services are Zenoh clients of the router, so every
message does):

- everything is denied unless a rule allows it (``default_permission: deny``);
- egress (router -> a service): every message under the fleet's prefix, to every authenticated
  service (the fleet's members may read the fleet; an unauthenticated process never gets a session),
  except the robots' private state: data on ``robot/<id>/state/private`` goes only to that robot, its
  own LCI and the session recorder (DESIGN.md's read fence; ``Keys.public`` lists the rest);
- ingress (a service -> router): subscriptions and liveliness reads under the prefix for everyone;
  writes only on the service's own keys: a robot under ``robot/<its id>/``, an LCI its robot's action
  and ``lci/<its id>/`` (queryables, replies, events, requests) and queries to its own policy; only
  the teacher and the GUI may query ``lci/*/demonstration|correction|undo|mode``; the clock puts
  the clock; the policy service serves ``policy/*`` and puts ``policy/*/model``; each its own liveliness token.

Subjects are Zenoh usernames (``transport/auth/usrpwd``), one per service.
"""

from __future__ import annotations

from fleet.bus.keys import Keys
from fleet.topology import MAIN_ID, Process, processes

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
READ_MESSAGES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
DATA_MESSAGES = ["put", "delete", "reply"]  # what carries a value to the service that receives it


def services(cfg, teacher: str = "simulated", record: bool = False) -> list[Process]:
    """Every process of a fleet behind a router, in start order (the router itself is not one); the
    session recorder, if any, as ``recorder/main``."""
    return processes(cfg, record=record, recorder_id=MAIN_ID, teacher=teacher)


def _rule(rid: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def teacher_keys(keys: Keys) -> list[str]:
    """lci/*/demonstration|correction|undo|mode: what only a teacher may query."""
    return keys.commands("*")


def writes(keys: Keys, cfg, s: Process) -> list[tuple[list[str], list[str]]]:
    """(messages, key expressions) a service may send into the router beyond reading."""
    alive = ["liveliness_token"], [keys.alive(s.role, s.ident)]
    teach = teacher_keys(keys)
    if s.role == "robot":
        rid = s.ident
        own = keys.robot_tree(rid)
        return [alive, (["put", "delete", "declare_queryable", "reply"], [own]), (["query"], [keys.shared_any("*")])]
    if s.role == "lci":
        rid = s.ident
        pid = cfg.policy_id(rid)
        return [
            alive,
            (["put"], [keys.action(rid), keys.request(rid), keys.event(rid)]),
            (
                ["declare_queryable", "reply"],
                [keys.demonstration(rid), keys.correction(rid), keys.undo(rid), keys.mode(rid)],
            ),
            (["query"], [keys.policy_query(pid), keys.policy_train(pid), keys.shared_any(rid)]),
        ]
    if s.role == "policy":
        return [
            alive,
            (["declare_queryable", "reply"], [keys.policy_query("*"), keys.policy_train("*")]),
            (["put"], [keys.policy_model("*")]),  # a shared policy's model after each fit, to its LCIs
        ]
    if s.role == "teacher":
        return [alive, (["query"], teach), (["put"], [keys.teacher_tick(s.ident), keys.episode_end(s.ident)])]
    if s.role == "gui":
        return [alive, (["query"], teach), (["put"], [keys.episode_end(s.ident)])]
    if s.role == "clock":
        return [alive, (["put"], [keys.clock()])]
    if s.role == "recorder":
        return [alive]
    raise ValueError(f"service {s.name!r}: unknown role {s.role!r}")


def private_reads(keys: Keys, s: Process) -> list[str]:
    """Whose private state a service may receive: its own robot's (the robot, its LCI), everyone's (the
    session recorder), nobody's (everyone else)."""
    if s.role in ("robot", "lci"):
        return [keys.private_any(s.ident)]
    if s.role == "recorder":
        return [keys.private_any("*")]
    return []


def acl(cfg, svcs: list[Process]) -> dict:
    """The router's ``access_control`` block for these services."""
    keys = Keys(cfg.fleet.name)
    rules = [
        _rule("read-egress", ["egress"], [m for m in ALL_MESSAGES if m not in DATA_MESSAGES], [keys.all()]),
        _rule("read-egress-public", ["egress"], DATA_MESSAGES, keys.public()),
        _rule("read-ingress", ["ingress"], READ_MESSAGES, [keys.all()]),
    ]
    subjects, policies = [], []
    for s in svcs:
        names = []
        private = private_reads(keys, s)
        if private:
            rid = f"{s.name}-r0"
            rules.append(_rule(rid, ["egress"], DATA_MESSAGES, private))
            names.append(rid)
        for i, (messages, key_exprs) in enumerate(writes(keys, cfg, s)):
            rid = f"{s.name}-w{i}"
            rules.append(_rule(rid, ["ingress"], messages, key_exprs))
            names.append(rid)
        subjects.append({"id": s.name, "usernames": [s.name]})
        policies.append(
            {"id": s.name, "rules": ["read-egress", "read-egress-public", "read-ingress", *names], "subjects": [s.name]}
        )
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
