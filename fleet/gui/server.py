"""The teacher's web GUI: ``flexmlfd gui CONFIG --out DIR [--host H --port P]``.

One more Zenoh node of the fleet, holding no learning state. It folds what the robots, LCIs and the
clock publish into a ``FleetView`` and pushes it to every open page over a WebSocket; a click is a POST
that goes through the LCI's queryables, exactly as the simulated teacher's commands do, and the page
is told "done" only when the LCI's acknowledgement (sent once the record is on disk) comes back.
Who may send commands and read the page: ``fleet.gui.access``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import secrets
import socket
import threading
import time
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from fleet.bus.keys import Keys
from fleet.bus.messages import MODES, Correction, Demonstration, EpisodeEnd, ModeChange, Undo
from fleet.bus.node import Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.domains import arena_of, domain_of
from fleet.gui.access import TOKEN_META, PasswordGate, command_refusal, foreign_origin, page_password
from fleet.gui.end import end_of
from fleet.gui.team import PageTeam
from fleet.gui.view import FleetView, feature_meta
from fleet.teacher.allocation import get_allocation

log = logging.getLogger(__name__)
STATIC = Path(__file__).parent / "static"
OPS = ("demonstration", "correction", "undo", "mode", "hold")  # hold: ModeChange.hold, on the mode queryable
TEAM_OPS = ("take", "release")  # a team's page: take a robot from another's queue, give it back
CLAIM_S = 0.5  # a team's page says its claim (present, takes) at least this often
AWAY_S = 2.0  # ... and the person counts as gone this long after their last page closed (a reload is not leaving)
END_LINGER_S = 3.0  # after the end is on the page: time for every open page to get it before the GUI exits


class CommandError(ValueError):
    """A command from a page that cannot be sent; the message names the bad value."""


def spaces_of(cfg: Config) -> dict[str, dict]:
    """Each robot's own actions, features (name -> kind, in order) and ranges, for the panels."""
    out = {}
    domain = domain_of(cfg)
    for entry in cfg.robot_entries():
        mine = cfg.for_robot(entry.id)
        offered = domain.platform(entry.platform)
        meta = {}
        for f in mine.features:
            spec = offered.feature(f.name)  # validated: the platform offers it
            meta[f.name] = feature_meta(f.kind, f.type, spec.unit if spec else "", spec.absent if spec else None)
        out[entry.id] = {
            "actions": list(mine.actions),
            "features": {f.name: f.kind for f in mine.features},
            "ranges": [(f.min, f.max) for f in mine.features],
            "meta": meta,
        }
    return out


def parse_command(
    body: object, actions: list[str] | dict[str, list[str]], robots: list[str], me: str = "teacher"
) -> tuple[str, str, object]:
    """Check a page's command; return (robot, zenoh key kind, message to send). Pure. ``actions``: the
    fleet's actions, or each robot's own (a heterogeneous fleet); ``me``: a team's person, the teacher
    of a command whose ``teacher`` is None."""
    if not isinstance(body, dict):
        raise CommandError(f"command must be a JSON object, got {type(body).__name__}")
    rid, op = body.get("robot"), body.get("op")
    if rid not in robots:
        raise CommandError(f"robot {rid!r} is not one of this fleet's robots {robots}")
    if op not in OPS:
        raise CommandError(f"op {op!r}: choose from {list(OPS)}")
    teacher = me if "teacher" in body and body["teacher"] is None else f"gui:{body.get('teacher') or 'teacher'}"
    if op in ("demonstration", "correction"):
        action = body.get("action")
        mine = actions.get(rid, []) if isinstance(actions, dict) else actions
        if action not in mine:
            raise CommandError(f"action {action!r} is not one of robot {rid}'s actions {mine}")
        for name in ("request_id", "tick"):
            v = body.get(name)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise CommandError(f"{name} {v!r} is not a non-negative integer")
        if op == "demonstration":
            return rid, op, Demonstration(action=action, request_id=body.get("request_id"), teacher=teacher)
        return rid, op, Correction(action=action, tick=body.get("tick"), teacher=teacher)
    if op == "undo":
        return rid, op, Undo(teacher=teacher)
    mode = body.get("mode")
    if mode not in MODES:
        raise CommandError(f"mode {mode!r}: choose from {list(MODES)}")
    if op == "hold":
        if not isinstance(body.get("hold"), bool):
            raise CommandError(f"hold {body.get('hold')!r} is not true or false")
        return rid, op, ModeChange(mode=mode, teacher=teacher, hold=body["hold"])
    return rid, op, ModeChange(mode=mode, teacher=teacher)


class Gui:
    def __init__(
        self,
        cfg: Config,
        settings: ZenohSettings,
        ident: str = "main",
        exit_on_stop: bool = True,
        password: str | None = None,
        replay: bool = False,
        out_dir: str = ".",
        as_teacher: bool = False,
    ):
        """``as_teacher``: the page of person ``ident`` of a team (fleet/gui/team.py): this process is
        teacher/<ident>, shows the person's own queue and says what the person holds and took."""
        self.cfg, self.keys, self.out_dir = cfg, Keys(cfg.fleet.name), out_dir
        entries = cfg.robot_entries()
        self.view = FleetView(
            cfg.fleet.name,
            [(e.id, e.platform) for e in entries],
            cfg.actions,
            {f.name: f.kind for f in cfg.features},
            cfg.teacher.selection,
            cfg.clock.tick_s,
            cfg.clock.autonomy_window_s,
            arena_of(cfg),
            cfg.teacher.kind,
            cfg.clock.mode,
            ranges=[(f.min, f.max) for f in cfg.features],
            policy_of={r: cfg.policy_id(r) for r in cfg.robot_ids},
            settle_radius=cfg.teacher.settle_radius,
            spaces=spaces_of(cfg),
            replay=replay,
            mode_rule=(cfg.teacher.autonomy_after, cfg.teacher.autonomy_requests, cfg.teacher.cba_after),
        )
        self.lock = threading.Lock()
        self.exit_on_stop = exit_on_stop
        self.page_token = secrets.token_urlsafe(18)  # written into the page; every command must carry it
        self.password = password  # HTTP Basic on every request, when the page serves other hosts
        self.stopped_at: float | None = None
        self.ended_at: float | None = None  # the end (verdict, summary, files) is in the view since
        self.node = Node(self.keys, "teacher" if as_teacher else "gui", ident, settings)
        self.ident = ident
        self.team: PageTeam | None = None
        self.pages, self.claimed_at, self.away_since = 0, 0.0, 0.0
        if as_teacher:
            kinds = {e.id: e.kind for e in cfg.teacher_entries()}
            rule = get_allocation(cfg.teacher_for(ident).allocation) if ident in kinds else get_allocation("shared")
            self.team = PageTeam(ident, cfg.teacher_ids, cfg.robot_ids, rule, kinds)
        k = self.keys
        self.node.subscribe(k.clock(), "clock")
        self.node.subscribe(k.event("*"), "event")
        self.node.subscribe(k.request("*"), "request")
        self.node.subscribe(k.pose("*"), "pose")
        self.node.subscribe(k.status("*"), "status")
        for role in ("robot", "lci", "policy"):
            self.node.watch_alive(role, f"alive:{role}")
        if self.team is not None:  # the team's claims, and who of it is up
            self.node.subscribe(k.teacher_tick("*"), "claim")
            self.node.watch_alive("teacher", "alive:teacher")
        self._cache: tuple[int, str] = (-1, "")
        self.server = None  # the uvicorn server, once serving: its should_exit ends the WebSocket loops
        self._quit = threading.Event()
        self.pump = threading.Thread(target=self._pump, name="gui-pump", daemon=True)
        self.pump.start()

    # ------------------------------------------------------------ Zenoh -> view
    def _pump(self) -> None:
        v = self.view
        while not self._quit.is_set():
            self.say_claim()
            try:
                item = self.node.inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            with self.lock:
                if item.tag == "claim" and self.team is not None:
                    if self.team.on_claim(id_of(item.key), item.msg):
                        v.version += 1
                    continue
                if item.tag == "alive:teacher" and self.team is not None:
                    self.team.on_alive(id_of(item.key), bool(item.msg))
                    v.version += 1
                    continue
                if item.tag == "clock":
                    if self.team is not None:
                        self.team.tick = max(self.team.tick, item.msg.tick)
                    v.on_clock(item.msg)
                    if item.msg.stop and self.stopped_at is None:
                        self.stopped_at = time.monotonic()
                        if not self.replay:
                            threading.Thread(target=self._end, args=(item.msg.tick,), daemon=True).start()
                elif item.tag == "event":
                    v.on_event(item.msg)
                elif item.tag == "request":
                    v.on_request(item.msg)
                elif item.tag == "pose":
                    v.on_pose(self.keys.robot_of(item.key), item.msg)
                elif item.tag == "status":
                    v.on_status(self.keys.robot_of(item.key), item.msg)
                elif item.tag.startswith("alive:"):
                    v.on_alive(item.tag.split(":", 1)[1], id_of(item.key), bool(item.msg))

    @property
    def replay(self) -> bool:
        return self.view.replay

    def say_claim(self, now_too: bool = False) -> None:
        """A team's page: say who is here and what they took, every CLAIM_S (at once with ``now_too``)."""
        team = self.team
        if team is None:
            return
        now = time.monotonic()
        with self.lock:
            present = self.pages > 0 or now - self.away_since < AWAY_S
            changed = present != team.present
            team.pages = 1 if present else 0
            if changed:
                self.view.version += 1
            if not (now_too or changed or now - self.claimed_at >= CLAIM_S):
                return
            msg = team.claim()
        self.claimed_at = now
        self.node.publish(self.keys.teacher_tick(self.ident), msg)

    def page_opened(self, opened: bool) -> None:
        """A page of this GUI connected (or went): a team's person is here while one is open."""
        with self.lock:
            self.pages += 1 if opened else -1
            if not opened and self.pages == 0:
                self.away_since = time.monotonic()
        self.say_claim(now_too=opened)

    def _end(self, stop_tick: int) -> None:
        """The session has stopped: put its verdict, summary and files on the page."""
        try:
            end = end_of(self.cfg, self.out_dir, stop_tick)
        except Exception as exc:  # the page still says it has ended
            log.warning("gui: the session's end could not be summarised: %s", exc)
            end = {"learned": None, "why": f"the session has ended ({exc})", "rows": [], "files": {}, "evaluate": ""}
        with self.lock:
            self.view.end = end
            self.view.version += 1
        self.ended_at = time.monotonic()
        log.info("gui: session ended: %s", end["why"])

    def snapshot_json(self) -> tuple[int, str]:
        """The view as JSON, built once per version however many pages are open."""
        with self.lock:
            if self._cache[0] != self.view.version:
                snap = self.view.snapshot()
                if self.team is not None:  # a team's page: whose each robot is, the person's own queue
                    snap["team"] = self.team.snapshot(snap["queue"])
                self._cache = (self.view.version, json.dumps(snap))
            return self._cache

    def team_command(self, body: dict) -> tuple[int, dict]:
        """A team's page: take a robot from another's queue, or give it back. Returns (HTTP status, reply)."""
        op, rid = body.get("op"), body.get("robot")
        if self.team is None:
            return 409, {"ok": False, "op": op, "error": f"this page is not a team's: there is nobody to {op} from"}
        if rid not in self.cfg.robot_ids:
            return 400, {"ok": False, "op": op, "error": f"robot {rid!r} is not one of this fleet's robots"}
        with self.lock:
            (self.team.take if op == "take" else self.team.release)(rid)
            self.view.version += 1
            owner = self.team.view().owner(rid)
        self.say_claim(now_too=True)
        log.info("gui %s: %s %s", self.ident, "took" if op == "take" else "gave back", rid)
        return 200, {"ok": True, "op": op, "robot": rid, "owner": owner}

    # ------------------------------------------------------------ page -> LCI
    def end_episode(self, body: dict) -> tuple[int, dict]:
        """The page's "episode done": the clock ends the episode at the tick it decides next (a domain
        without task rules ends its episodes so; any domain may). Returns (HTTP status, reply)."""
        if self.view.replay:
            return 409, {"ok": False, "op": "episode_end", "error": "this page shows a replay; nothing was ended"}
        with self.lock:
            clk = self.view.clock
        if clk is None:
            return 503, {"ok": False, "op": "episode_end", "error": "the clock has not started; nothing was ended"}
        teacher = f"gui:{body.get('teacher') or 'teacher'}"
        self.node.publish(self.keys.episode_end(self.ident), EpisodeEnd(tick=clk.tick, teacher=teacher))
        return 200, {"ok": True, "op": "episode_end", "tick": clk.tick, "episode": clk.episode}

    def command(self, body: object) -> tuple[int, dict]:
        """Send one command and wait for the LCI's acknowledgement. Returns (HTTP status, reply)."""
        if isinstance(body, dict) and body.get("op") == "episode_end":
            return self.end_episode(body)
        if isinstance(body, dict) and body.get("op") in TEAM_OPS:
            return self.team_command(body)
        if self.team is not None and isinstance(body, dict):  # a team's person is the teacher of their labels
            body = {**body, "teacher": None}
        with self.lock:
            robots = list(self.view.robots)
        try:
            rid, op, msg = parse_command(body, {r: self.view.actions_of(r) for r in robots}, robots, self.ident)
        except CommandError as exc:
            return 400, {"ok": False, "error": str(exc)}
        if self.view.replay:
            return 409, {
                "ok": False,
                "robot": rid,
                "op": op,
                "error": f"{rid}: this page shows a replay; the {op} was not sent (nobody records it)",
            }
        with self.lock:
            r = self.view.robots[rid]
            connected = r.lci_alive
        if not connected:
            return 503, {
                "ok": False,
                "robot": rid,
                "op": op,
                "error": f"{rid}: its LCI is not connected; the {op} was not sent",
            }
        key = getattr(self.keys, "mode" if op == "hold" else op)(rid)
        t = self.cfg.gui.ack_timeout_s
        replies = self.node.get(key, msg, timeout=t)
        if not replies:
            return 504, {
                "ok": False,
                "robot": rid,
                "op": op,
                "error": f"{rid}: no acknowledgement from its LCI within {t:g} s; the {op} is not recorded",
            }
        ack = replies[0][1]
        out = {
            "ok": ack.ok,
            "robot": rid,
            "op": op,
            "seq": ack.seq,
            "mode": ack.mode,
            "trained": ack.trained,
            "action": getattr(msg, "action", None),
            "request_id": getattr(msg, "request_id", None),
            "tick": getattr(msg, "tick", None),
        }
        if not ack.ok:
            out["error"] = f"{rid}: the LCI refused the {op}: {ack.error}"
            return 409, out
        return 200, out

    def close(self) -> None:
        self._quit.set()
        self.pump.join(timeout=2)
        self.node.close()

    # ------------------------------------------------------------ the web app
    def app(self) -> Starlette:
        page = (STATIC / "index.html").read_text().replace("<head>", "<head>\n" + TOKEN_META.format(self.page_token), 1)

        async def index(_req: Request):
            return HTMLResponse(page, headers={"Cache-Control": "no-store"})

        async def state(_req: Request):
            _v, body = await run_in_threadpool(self.snapshot_json)
            return JSONResponse(json.loads(body))

        async def command(req: Request):
            refused = command_refusal(req.headers, req.url.scheme, self.page_token)
            if refused is not None:
                who = req.headers.get("origin") or (req.client.host if req.client else "?")
                self.node.refuse(f"gui{req.url.path} from {who}", refused[1], "refused")
                return JSONResponse({"ok": False, "error": refused[1]}, status_code=refused[0])
            try:
                body = await req.json()
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                return JSONResponse({"ok": False, "error": f"request body is not JSON: {exc}"}, status_code=400)
            status, reply = await run_in_threadpool(self.command, body)
            if not reply["ok"]:
                log.warning("gui: %s", reply["error"])
            return JSONResponse(reply, status_code=status)

        async def ws(sock: WebSocket):
            if foreign_origin(sock.headers.get("origin"), sock.url.scheme, sock.headers.get("host")):
                self.node.refuse(f"gui/ws from {sock.headers.get('origin')}", "another site's page", "refused")
                await sock.close(code=1008)  # policy violation
                return
            await sock.accept()
            await run_in_threadpool(self.page_opened, True)
            last = -1
            try:
                while not (self.server is not None and self.server.should_exit):
                    v, body = await run_in_threadpool(self.snapshot_json) if self.view.version != last else (last, None)
                    if body is not None:
                        await sock.send_text(body)
                        last = v
                    await asyncio.sleep(0.1)
                await sock.close(code=1001)  # going away: the page says the GUI is not reachable
            except (WebSocketDisconnect, RuntimeError, ConnectionError):
                return
            finally:
                await run_in_threadpool(self.page_opened, False)

        async def favicon(_req: Request):
            return Response(status_code=204)

        app = Starlette(
            routes=[
                Route("/", index),
                Route("/favicon.ico", favicon),
                Route("/api/state", state),
                Route("/api/command", command, methods=["POST"]),
                WebSocketRoute("/ws", ws),
                Mount("/static", StaticFiles(directory=STATIC), name="static"),
            ]
        )
        if self.password:
            return PasswordGate(app, self.password, lambda key, why: self.node.refuse(key, why, "refused"))
        return app


def bind(host: str, port: int) -> socket.socket:
    """The page's listening socket, bound before anything is served (port 0: any free port)."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
    except OSError as exc:
        s.close()
        raise OSError(f"gui: cannot listen on {host}:{port}: {exc.strerror}") from None
    s.listen(64)
    return s


def main(
    cfg: Config,
    settings: ZenohSettings,
    out_dir: str = ".",
    host: str | None = None,
    port: int | None = None,
    ident: str = "main",
    exit_on_stop: bool = True,
    password_file: str | None = None,
    replay: bool = False,
    as_teacher: bool = False,
) -> int:
    """``as_teacher``: the page of one person of a team, teacher/<ident> (fleet/gui/team.py)."""
    host = host or cfg.gui.host
    port = cfg.gui.port if port is None else port
    password = page_password(host, password_file)
    sock = bind(host, port)
    url = f"http://{host if ':' not in host else '[' + host + ']'}:{sock.getsockname()[1]}/"
    gui = Gui(cfg, settings, ident, exit_on_stop, password, replay, out_dir, as_teacher)
    server = uvicorn.Server(
        uvicorn.Config(
            gui.app(), log_level="warning", lifespan="off", ws="websockets-sansio", timeout_graceful_shutdown=1
        )
    )

    def watch_stop() -> None:  # the run is over: give pages a moment to show the end, then exit
        while not server.should_exit:
            now = time.monotonic()
            if gui.exit_on_stop and gui.stopped_at is not None:
                shown = gui.ended_at is not None and now - gui.ended_at > END_LINGER_S
                if shown or now - gui.stopped_at > 8.0 or (gui.replay and now - gui.stopped_at > 2.0):
                    server.should_exit = True  # (the launcher stops what is still up 10 s after the stop)
            time.sleep(0.2)

    gui.server = server
    threading.Thread(target=watch_stop, daemon=True).start()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / f"gui-{ident}.url").write_text(url + "\n")
    print(f"teacher's page: {url}", flush=True)
    log.info("gui %s serving %s", ident, url)
    try:
        server.run(sockets=[sock])  # uvicorn handles SIGTERM/SIGINT: a clean exit
    finally:
        gui.close()
    return 0
