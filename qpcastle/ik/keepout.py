r"""Keep-out zones about the UR5's three singularities, as mink limits (control barriers).

Each zone is the set where a barrier function is negative, :math:`h(q) < 0`.  Linearising the
discrete barrier condition :math:`h(q + \Delta q) \ge (1 - \gamma)\, h(q)` gives one QP row

.. math::

    -\nabla h(q)^T \Delta q \le \gamma\, h(q), \qquad \gamma \in (0, 1],

in mink's convention :math:`G \Delta q \le h` on the displacement :math:`\Delta q = v\,dt` of
one step (like :class:`mink.ConfigurationLimit`, the row does not depend on dt: h is a position
quantity).  Approaching the boundary, h can shrink by at most the fraction γ per step, so the arm
slows down geometrically and stops on it.

Inside a zone (h < 0, e.g. a start configuration there) the same row asks for recovery: h must
grow by γ|h| to first order.  Over a short step the speed limit may not allow that; with
``hold_inside = True`` the row becomes :math:`-\nabla h^T \Delta q \le 0` instead (no deeper),
which Δq = 0 always satisfies.  :class:`qpcastle.ik.qp.QPIK` tries recovery first and holds when
the QP is infeasible.

The three zones (see :mod:`qpcastle.model.robot` for det J):

- :class:`ShoulderKeepout`: :math:`h = \rho(q) - r`, ρ the distance (m) of the wrist centre from
  the joint-1 axis;
- :class:`WristKeepout`: :math:`h = |\sin q_5| - \varepsilon` (-);
- :class:`ElbowKeepout`: :math:`h = |\sin q_3| - \varepsilon` (-).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mink import Configuration, Constraint, Limit, LimitDefinitionError

from .settings import KeepoutSettings

__all__ = [
    "MODEL_AGREEMENT",
    "BarrierLimit",
    "ShoulderKeepout",
    "WristKeepout",
    "ElbowKeepout",
    "keepout_limits",
]

_DEFAULT_KEEPOUT = KeepoutSettings()  # settings are frozen: one shared default is safe


def _check_gain(cls: type, gain: float) -> float:
    if not (np.isfinite(gain) and 0.0 < gain <= 1.0):
        raise LimitDefinitionError(f"{cls.__name__}: gain must be in (0, 1], got {gain}")
    return float(gain)


class BarrierLimit(Limit):
    r"""A scalar barrier :math:`h(q) \ge 0` as the row :math:`-\nabla h^T \Delta q \le \gamma h`.

    Subclasses implement :meth:`barrier_and_gradient`.  ``G`` and ``h`` are scratch buffers
    reused at every call (the returned constraint is valid until the next call).

    Attributes:
        gain: γ in (0, 1].
        hold_inside: inside the zone (h < 0), bound the row by 0 (no deeper) instead of γ h
            (recover by γ|h|).
        value: h(q) at the last :meth:`compute_qp_inequalities` call (nan before the first).
    """

    def __init__(self, model: mujoco.MjModel, gain: float, hold_inside: bool = False):
        self.model = model
        self.gain = _check_gain(type(self), gain)
        self.hold_inside = bool(hold_inside)
        self._G = np.zeros((1, model.nv))
        self._h = np.zeros(1)
        self.value = float("nan")

    def barrier_and_gradient(self, configuration: Configuration) -> tuple[float, np.ndarray]:
        """(h(q), ∇h(q) of shape (nv,)) at the configuration's current kinematics."""
        raise NotImplementedError

    def barrier(self, configuration: Configuration) -> float:
        """h(q) at the configuration's current kinematics (>= 0 outside the zone)."""
        return self.barrier_and_gradient(configuration)[0]

    def compute_qp_inequalities(self, configuration: Configuration, dt: float) -> Constraint:
        r"""The row :math:`-\nabla h^T \Delta q \le \gamma h` (0 for h < 0 when
        ``hold_inside``); dt is unused: h is a position quantity, Δq the step's displacement."""
        del dt
        h, grad = self.barrier_and_gradient(configuration)
        self.value = h
        np.negative(grad, out=self._G[0])
        self._h[0] = 0.0 if (h < 0.0 and self.hold_inside) else self.gain * h
        return Constraint(G=self._G, h=self._h)


class ShoulderKeepout(BarrierLimit):
    r"""Keep the wrist centre at least ``radius`` from the axis of joint 1.

    With :math:`o` and :math:`u` the origin and unit z axis of the base body (the joint-1 axis)
    and :math:`p(q)` the wrist-centre site, all in the world,

    .. math::

        d = (I - u u^T)(p - o), \qquad \rho = |d|, \qquad h = \rho - r \;\text{(m)},
        \qquad \nabla h = J_p^T \, d / \rho,

    with :math:`J_p` (3, nv) the site's translational Jacobian (``mj_jacSite``; the projection
    drops out because :math:`d \perp u`).  ρ is bounded below by d4 = 0.10915 m, reached in the
    shoulder singularity, so ``radius`` must exceed that to mean anything.

    The row is exact to first order; the linearisation error is second order in Δq (centripetal
    terms of the arm), at most µm at the 500 Hz control rate but more over a long solve step;
    :class:`qpcastle.ik.qp.QPIK` shortens any step that would end inside.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        radius: float,
        gain: float = 0.5,
        site: str = "wrist_centre",
        base_body: str = "base_link",
    ):
        super().__init__(model, gain)
        if not (np.isfinite(radius) and radius > 0.0):
            raise LimitDefinitionError(
                f"ShoulderKeepout: radius must be positive (m), got {radius}"
            )
        self.radius = float(radius)
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if self.site_id < 0:
            raise LimitDefinitionError(f"ShoulderKeepout: model has no site '{site}'")
        self.base_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_body)
        if self.base_id < 0:
            raise LimitDefinitionError(f"ShoulderKeepout: model has no body '{base_body}'")
        self._jacp = np.zeros((3, model.nv))
        self._grad = np.zeros(model.nv)

    def radial(self, configuration: Configuration) -> np.ndarray:
        """d (3,): the wrist centre's offset from the joint-1 axis, perpendicular to it (m)."""
        data = configuration.data
        o = data.xpos[self.base_id]
        u = data.xmat[self.base_id, 2::3]  # third column of the row-major rotation
        r = data.site_xpos[self.site_id] - o
        return r - (r @ u) * u

    def barrier_and_gradient(self, configuration: Configuration) -> tuple[float, np.ndarray]:
        d = self.radial(configuration)
        rho = float(np.sqrt(d @ d))
        mujoco.mj_jacSite(self.model, configuration.data, self._jacp, None, self.site_id)
        if rho > 1e-12:
            np.dot(d / rho, self._jacp, out=self._grad)
        else:
            self._grad[:] = 0.0
        return rho - self.radius, self._grad


class _SineKeepout(BarrierLimit):
    r""":math:`h = |\sin q_j| - \varepsilon`, :math:`\nabla h = \operatorname{sign}(\sin q_j)
    \cos q_j\, e_j` for one hinge joint j."""

    joint: str = ""

    def __init__(self, model: mujoco.MjModel, eps: float, gain: float = 0.5):
        super().__init__(model, gain)
        name = type(self).__name__
        if not (np.isfinite(eps) and 0.0 < eps < 1.0):
            raise LimitDefinitionError(f"{name}: eps must be in (0, 1), got {eps}")
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, self.joint)
        if jid < 0:
            raise LimitDefinitionError(f"{name}: model has no joint '{self.joint}'")
        if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
            raise LimitDefinitionError(f"{name}: joint '{self.joint}' is not a hinge")
        self.eps = float(eps)
        self.qposadr = int(model.jnt_qposadr[jid])
        self.dofadr = int(model.jnt_dofadr[jid])
        self._grad = np.zeros(model.nv)

    def barrier_and_gradient(self, configuration: Configuration) -> tuple[float, np.ndarray]:
        q = float(configuration.data.qpos[self.qposadr])
        s = np.sin(q)
        self._grad[self.dofadr] = np.sign(s) * np.cos(q)
        return abs(s) - self.eps, self._grad


class WristKeepout(_SineKeepout):
    r"""Keep the wrist out of its singularity: :math:`h = |\sin q_5| - \varepsilon \ge 0`.

    q5 is ``wrist_2_joint`` (rad); the zone is a band of half-width asin ε about q5 = kπ, where
    the wrist-1 and wrist-3 axes are parallel.  Row: :math:`-\operatorname{sign}(s_5) c_5\,
    \Delta q_5 \le \gamma h`.  As |sin| is concave between its zeros, the linearised row never
    lets a step cross the boundary.
    """

    joint = "wrist_2_joint"


class ElbowKeepout(_SineKeepout):
    r"""Keep the elbow out of its singularity: :math:`h = |\sin q_3| - \varepsilon \ge 0`.

    q3 is ``elbow_joint`` (rad); the zone is a band of half-width asin ε about q3 = 0 (arm
    stretched) and q3 = ±π (folded).  Row: :math:`-\operatorname{sign}(s_3) c_3\, \Delta q_3 \le
    \gamma h`; as for :class:`WristKeepout`, no step crosses the boundary.
    """

    joint = "elbow_joint"


#: How far (m for the shoulder, in |sin q| for the wrist and elbow) the QP's zones reach beyond
#: the stated ones.  A barrier row makes the arm approach a boundary geometrically and rest on
#: it, where h is zero up to rounding: evaluated in another kinematics (Pinocchio's, the
#: robot's own, which the MuJoCo model agrees with to 1e-9 m, tests/test_mjcf.py) a sample held
#: on the QP's boundary could read h = -1e-16.  Grown by this much, the QP's zone contains the
#: stated one in any kinematics that agrees with the MuJoCo model to it, and the stated zone's
#: h >= 0 holds at every sample, not just to first order.
MODEL_AGREEMENT = 1e-9


def keepout_limits(
    model: mujoco.MjModel, settings: KeepoutSettings = _DEFAULT_KEEPOUT
) -> tuple[ShoulderKeepout, WristKeepout, ElbowKeepout]:
    """The three keep-outs with the radii, bands and gain of ``settings``, each grown by
    :data:`MODEL_AGREEMENT`."""
    return (
        ShoulderKeepout(model, settings.r_shoulder + MODEL_AGREEMENT, settings.gain),
        WristKeepout(model, settings.eps_wrist + MODEL_AGREEMENT, settings.gain),
        ElbowKeepout(model, settings.eps_elbow + MODEL_AGREEMENT, settings.gain),
    )
