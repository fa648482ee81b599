"""How the supervisor answered each injected fault: the first recovery in its event log.

The fault injector (:mod:`qpcastle.sim.faults`) logs when each fault fired, in simulated
seconds; the supervisor, never told, logs what it does on the same clock.  A fault's
*response* is the first event at or after the fault's time whose state is a recovery
(:data:`RECOVERY_STATES`: a frame captured again, a protective stop handled, a skill retried,
a block searched for or re-identified, the build's final check reopening a target, a target
given up), with the seconds it took.  None means the run went on with no recovery event
after it (a bumped block the supervisor had not yet looked for is found where it lies, and
nothing in the log marks that).  Scoring side: the supervisor does not import this.
"""

from __future__ import annotations

__all__ = ["RECOVERY_STATES", "with_responses"]

#: The event states that are the supervisor's recoveries.
RECOVERY_STATES = frozenset(
    {"RETAKE", "STOP", "RETRY", "RELEASE", "SEARCH", "REIDENTIFY", "REBUILD", "FAILED"}
)


def with_responses(faults: list[dict], events: list[dict]) -> list[dict]:
    """``faults`` (:meth:`FaultInjector.report`) with each fault event given its
    ``response``: ``{"t", "after_s", "state", "block", "detail"}`` of the first recovery
    event at or after it, or None; ``events`` are the supervisor's (``t``, ``state``,
    ``block``, ``detail``), in time order."""
    rec = [e for e in events if e.get("state") in RECOVERY_STATES]
    out = []
    for f in faults:
        evs = []
        for e in f.get("events", []):
            first = next((r for r in rec if r["t"] >= e["t"] - 1e-9), None)
            response = None
            if first is not None:
                response = {
                    "t": first["t"],
                    "after_s": round(first["t"] - e["t"], 3),
                    "state": first["state"],
                    "block": first.get("block", ""),
                    "detail": str(first.get("detail", ""))[:200],
                }
            evs.append(e | {"response": response})
        out.append(f | {"events": evs})
    return out
