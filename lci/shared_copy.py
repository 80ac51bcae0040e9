"""An LCI's copy of a shared policy (a common policy, or a group's): plain state, no Zenoh.

A shared policy changes with every robot's demonstrations, not only this LCI's, so its copy is used
only while it is the model the policy service would answer with. The service puts the model after
each fit (``policy/<pid>/model``, before it answers the train requests the fit includes) and the LCI
keeps the newest it has heard. Which version it must have comes with the lockstep: every
demonstration, correction and undo of tick t is acknowledged with the version its train reply gave
(``Ack.policy_version``), each simulated teacher's done with t carries the highest of its tick
(``TeacherTick.policies``), and an LCI runs t+1 only after every teacher's done with t, when no train
of t+1 can have begun (a teacher teaches at t+1 only once every LCI's event of t+1 is in). So at t+1
the service holds exactly the newest version those dones name. A copy older than that is not used: the
decision is a query, whose reply also carries the current model (``PolicyQuery.model``, asked for once
per version). A query's reply says the service's own version, which replaces what the LCI thought it
must have (a stale count after the service restarted cannot keep it asking for ever).
"""

from __future__ import annotations

from fleet.bus.messages import PolicyModel
from policy_service.model import Model, Params, from_wire


class SharedCopy:
    """The newest model of a shared policy this LCI has heard, and the version it must have to use it."""

    def __init__(self, params: Params):
        self.params = params
        self.model: Model | None = None
        self.must = 0  # the service holds at least this version (so at least this one decides)
        self.asked = -1  # the must-have version a query last asked the model for (once per version)

    def take(self, msg: PolicyModel) -> str | None:
        """A model put by the service or carried by a query's reply: kept if newer than the copy. The
        reason it is refused (it does not fit this policy), else None."""
        if self.model is not None and msg.version <= self.model.version:
            return None
        try:
            self.model = from_wire(msg, self.params)
        except ValueError as exc:
            return f"the shared policy's model: {exc}"
        return None

    def must_have(self, version: int) -> None:
        """The service holds at least ``version`` (a teacher's done, this LCI's own train reply)."""
        self.must = max(self.must, version)

    def service_has(self, version: int) -> None:
        """A query's reply: the service's current version, in its own words."""
        self.must = version

    def current(self) -> Model | None:
        """The copy to decide with now, or None (none yet, or older than the service's: ask it)."""
        m = self.model
        return m if m is not None and m.version >= self.must else None

    def want_model(self) -> bool:
        """Whether the query made instead should bring the current model (once per must-have version)."""
        if self.asked == self.must:
            return False
        self.asked = self.must
        return True

    def reset(self) -> None:
        """The policy service went or came back: its versions start again; nothing heard so far holds."""
        self.model, self.must, self.asked = None, 0, -1
