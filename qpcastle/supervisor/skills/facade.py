"""The supervisor's one entry to the skills: :class:`Skills`, whose methods plan (purely) and
run the skills of the per-skill modules, raising the skills' errors as before (a
:class:`~.base.Refusal` becomes the error the skill raises for it)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...perception.types import BlockObservation
from ..clearance import Obstacle
from .base import Held, Refusal, SkillContext, SkillError, Unreachable
from .geometry import centre_xy as _centre_xy
from .geometry import on_free_table as _on_free_table
from .grip import check_empty as _check_empty
from .pick import PickPlan, execute_pick, plan_pick
from .place import execute_place, plan_place
from .relocate import relocated_pose as _relocated_pose
from .slide import Slide, execute_slide, plan_slide
from .tip import Push, execute_push, plan_push
from .turn import Turn, execute_turn, plan_turn, turn_plan
from .turn import turn_landing as _turn_landing
from .turn import turned_pose as _turned_pose

__all__ = ["Skills"]


def _or_raise(plan, error: type[Exception]):
    """``plan``, or ``error`` raised with the reason if it is a :class:`Refusal`."""
    if isinstance(plan, Refusal):
        raise error(plan.reason)
    return plan


class Skills(SkillContext):
    """Pick, place, turn and relocate blocks with :class:`Motion`.

    Args:
        motion: the motion primitives; workcell: table (heights); settings: :class:`SkillSettings`.
        open_width: the gripper's largest opening (m).
    """

    def check_empty(self) -> None:
        """Close the gripper and open it again where it is: raise :class:`StillHeld` when the
        pads stop more than ``empty_width`` apart (:func:`~.grip.check_empty`)."""
        _check_empty(self)

    def pick_plan(
        self, obs: BlockObservation, strict: bool = True, across=None, axes=()
    ) -> PickPlan:
        """The plan :meth:`pick` runs (:func:`~.pick.plan_pick`; ``axes``: the block axes
        its place will hold it by, first); raises :class:`Unreachable` if no grasp pose is
        reachable.  Planned once, it also tells :meth:`crowding`."""
        return _or_raise(plan_pick(self, obs, strict, across, axes), Unreachable)

    def pick(
        self, obs: BlockObservation, strict: bool = True, across=None, plan: PickPlan | None = None
    ) -> Held:
        """Vertical grasp of an observed block: a transfer that lands vertically on the grasp
        pose with the gripper opening on the way, close, check the width the gripper reports
        (``strict=False``: only that it holds something, for a lying block being moved; then,
        if no other grasp is reachable, across its studs too: :func:`~.pick.stud_plans`;
        ``across``: a stopped grasp's closing axis, see :func:`~.pick.plan_pick`).
        Raises :class:`Unreachable` if no grasp pose is reachable, :class:`SkillError` on a
        failed grasp (the gripper is opened and lifted first), :class:`DescentStopped` if the
        way down was stopped.  The block is lifted by the next move (:meth:`place` leaves
        vertically).  ``plan``: :meth:`pick_plan`'s, if planned already."""
        return execute_pick(self, plan or self.pick_plan(obs, strict, across)).held

    def place(
        self,
        held: Held,
        T_world_block: pin.SE3,
        symmetric: bool = True,
        grip_yaws: tuple[float, ...] = (),
    ) -> pin.SE3:
        """Put the held block at ``T_world_block`` (its bottom ``place_clearance`` above the
        support), release and retreat.  The transfer rises on a vertical line off the blocks
        it was picked from, and lands on one onto the blocks it is put on
        (``traj.path.landing``; see :func:`~qpcastle.traj.task_paths.transfer_path`).
        ``symmetric``: any yaw of the class's symmetry will do (the one nearest the wrist is
        used); ``grip_yaws``: a design's grip for the block (:func:`~.place.plan_place`).
        Returns the block pose commanded."""
        plan = _or_raise(plan_place(self, held, T_world_block, symmetric, grip_yaws), Unreachable)
        return execute_place(self, plan).pose_after

    def relocated_pose(self, obs: BlockObservation, xy: np.ndarray, dyaw: float = 0.0):
        """The block pose after :meth:`relocate` to ``xy`` turned by ``dyaw`` about world z."""
        return _relocated_pose(obs, xy, dyaw)

    def relocate(
        self,
        obs: BlockObservation,
        xy: np.ndarray,
        dyaw: float = 0.0,
        across=None,
        plan: PickPlan | None = None,
    ) -> pin.SE3:
        """Vertical grasp, carry to ``xy`` (world, m) keeping the posture (turned by ``dyaw``
        about the vertical), put down.  Returns the commanded block pose.  ``across``: see
        :func:`~.pick.plan_pick`; ``plan``: the pick's (``strict=False``), if planned
        already.  (Through :meth:`pick` and :meth:`place`, as
        :func:`~.relocate.execute_relocate` does, so that what stands in for either serves
        here too.)"""
        held = self.pick(obs, strict=False, across=across, plan=plan)
        return self.place(held, self.relocated_pose(obs, xy, dyaw), symmetric=False)

    @staticmethod
    def centre_xy(obs: BlockObservation) -> np.ndarray:
        """World xy of the centre of the block's box, studs included (where it is relocated
        to)."""
        return _centre_xy(obs)

    def on_free_table(self, xy: np.ndarray, margin: float) -> bool:
        """Whether points (N, 2) lie on the table ``margin`` (m) inside its edges and that far
        from the electronics box."""
        return _on_free_table(self, xy, margin)

    def turn_poses(self, obs: BlockObservation, turn: Turn) -> list[tuple]:
        """The reachable tilted grasps of a turn: (T_pre, T_grasp, theta, closing axis) for
        each way the gripper can hold the block.  Raises :class:`SkillError` if none."""
        return list(_or_raise(plan_turn(self, obs, turn), SkillError).options)

    def turn(self, obs: BlockObservation, turn: Turn, options: list | None = None) -> pin.SE3:
        """One re-orientation turn of an observed block (see :mod:`.turn`): tilted
        approach along the tool axis, close across the turn axis, lift while turning by
        ``turn.angle`` about the closing axis, lower until the block is ``drop_clearance``
        above the table, release, back off.  ``options``: from :meth:`turn_poses`.  Returns
        the predicted block pose."""
        if options is None:
            options = self.turn_poses(obs, turn)
        return execute_turn(self, turn_plan(self, obs, turn, options)).pose_after

    @staticmethod
    def turn_landing(obs: BlockObservation, turn: Turn) -> np.ndarray:
        """Where a turn puts the block down (N, 2 world xy, m): its surface points turned by
        ``turn.angle`` about the horizontal closing axis through the grasp point, as
        :meth:`turn` holds and lowers it (the pads keep the grasp point's xy)."""
        return _turn_landing(obs, turn)

    def turned_pose(self, obs: BlockObservation, turn: Turn) -> pin.SE3:
        """The block pose a turn leaves (a prediction): ``obs``'s pose turned by
        ``turn.angle`` about the closing axis through the grasp point, as
        :meth:`turn_landing`, and lowered onto the table (its lowest surface point at the
        table top)."""
        return _turned_pose(self, obs, turn)

    def push_plan(self, obs: BlockObservation) -> Push:
        """The tip-over push of a block lying on a side with its stud axis horizontal (see
        :mod:`.tip`).  Raises :class:`SkillError` if the block does not lie so, would slide,
        the push is out of reach or would tip it off the free table."""
        return _or_raise(plan_push(self, obs), SkillError)

    def push_over(self, obs: BlockObservation, push: Push | None = None) -> pin.SE3:
        """Tip a lying block onto its bottom by pushing its stud side (see :meth:`push_plan`):
        close the gripper on the way, land behind the block, push, lift straight up.
        Returns the predicted block pose."""
        push = push or self.push_plan(obs)
        return execute_push(self, push).pose_after

    def slide_plan(self, obs: BlockObservation, away: np.ndarray | None = None) -> Slide:
        """The slide push of a block by the box away from it, or along ``away`` (world xy;
        see :mod:`.slide`).  Raises :class:`SkillError` if the block lies on the box, no
        start is in reach, or the block would leave the free table."""
        return _or_raise(plan_slide(self, obs, away), SkillError)

    def crowding(
        self, obs: BlockObservation, strict: bool = False, plan: PickPlan | None = None
    ) -> Obstacle | None:
        """The block known that the open pads of ``obs``'s grasp come down onto where every
        reachable vertical grasp of :meth:`pick` (``strict`` as there; ``plan``: its plan,
        if planned already) has its pads meet another block (:func:`~.pick.pads_blocker`);
        None if one keeps clear or none is reachable."""
        if plan is None:
            plan = plan_pick(self, obs, strict)
        return None if isinstance(plan, Refusal) else plan.blocker

    def slide(self, obs: BlockObservation, plan: Slide | None = None) -> pin.SE3:
        """Push a block by the box away from it (:meth:`slide_plan`): close the gripper on
        the way, land behind the block, push it slowly (``push_speed``), lift straight up.
        Returns the predicted block pose (its yaw is not known: a corner pushed turns it)."""
        plan = plan or self.slide_plan(obs)
        return execute_slide(self, plan).pose_after
