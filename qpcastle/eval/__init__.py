"""Scoring against the simulator's ground truth (never imported by the supervisor)."""

from .recovery import with_responses
from .score import ContactMonitor, score_run

__all__ = ["ContactMonitor", "score_run", "with_responses"]
