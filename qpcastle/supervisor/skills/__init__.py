"""Skills: the motion recipes that pick, place, re-orient and relocate one block, from what the
camera measured (a :class:`~qpcastle.perception.BlockObservation`) and what the gripper
reports.

One module a skill, one contract (:mod:`.base`): ``plan_X(ctx, ...)`` returns the skill's
plan or a :class:`Refusal` and moves nothing; ``execute_X(ctx, plan)`` runs it and returns a
:class:`SkillResult`.

* :mod:`.pick` (:func:`plan_pick`, :func:`execute_pick`: :class:`PickPlan`)
* :mod:`.place` (:func:`plan_place`, :func:`execute_place`: :class:`PlacePlan`)
* :mod:`.relocate` (:func:`plan_relocate`, :func:`execute_relocate`: :class:`RelocatePlan`)
* :mod:`.turn` (:func:`plan_turn`, :func:`execute_turn`: :class:`TurnPlan`; the turn search
  of :mod:`.reorient`)
* :mod:`.tip` (:func:`plan_push`, :func:`execute_push`: :class:`Push`)
* :mod:`.slide` (:func:`plan_slide`, :func:`execute_slide`: :class:`Slide`)

:class:`Skills` (:mod:`.facade`) is the supervisor's entry: its methods plan and run them,
raising the skills' errors.
"""

from .base import (
    DescentStopped,
    Held,
    Missed,
    Refusal,
    SkillContext,
    SkillError,
    SkillResult,
    StillHeld,
    Unreachable,
    attempt,
)
from .facade import Skills
from .pick import Picked, PickPlan, askew_angle, askew_width, execute_pick, plan_pick
from .place import PlacePlan, execute_place, plan_place
from .relocate import RelocatePlan, execute_relocate, plan_relocate
from .settings import SkillSettings
from .slide import Slide, execute_slide, plan_slide
from .tip import Push, execute_push, plan_push
from .turn import (
    Turn,
    TurnPlan,
    execute_turn,
    plan_turn,
    reorientation_plan,
    reorientation_plans,
    tipping_turns,
)

__all__ = [
    "SkillContext",
    "DescentStopped",
    "Held",
    "Missed",
    "PickPlan",
    "Picked",
    "PlacePlan",
    "Push",
    "Refusal",
    "RelocatePlan",
    "SkillError",
    "SkillResult",
    "SkillSettings",
    "Skills",
    "Slide",
    "StillHeld",
    "Turn",
    "TurnPlan",
    "Unreachable",
    "askew_angle",
    "askew_width",
    "attempt",
    "execute_pick",
    "execute_place",
    "execute_push",
    "execute_relocate",
    "execute_slide",
    "execute_turn",
    "plan_pick",
    "plan_place",
    "plan_push",
    "plan_relocate",
    "plan_slide",
    "plan_turn",
    "reorientation_plan",
    "reorientation_plans",
    "tipping_turns",
]
