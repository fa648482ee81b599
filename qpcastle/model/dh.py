"""Denavit-Hartenberg parameters of the UR5 (classic) and the DH forward kinematics.

Standard DH: T_{i-1,i} = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).  The chain goes from the DH base
frame (``base`` in the URDF) to the flange (``tool0``).  Units: metres, radians.
These numbers only serve the closed-form solver and the cross-check of the URDF; the URDF stays
the source of the kinematics (a test checks that both agree to 1e-9 m).
"""

from __future__ import annotations

import numpy as np

__all__ = ["D", "A", "ALPHA", "fk_base_tool0"]

D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
A = np.array([0.0, -0.42500, -0.39225, 0.0, 0.0, 0.0])
ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


def fk_base_tool0(q: np.ndarray) -> np.ndarray:
    """DH forward kinematics: T_base_tool0 of shape (..., 4, 4) for q of shape (..., 6)."""
    q = np.asarray(q, dtype=float)
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    ca, sa = np.cos(ALPHA), np.sin(ALPHA)
    for i in range(6):
        ct, st = np.cos(q[..., i]), np.sin(q[..., i])
        Ti = np.zeros(q.shape[:-1] + (4, 4))
        Ti[..., 0, 0], Ti[..., 0, 1], Ti[..., 0, 2], Ti[..., 0, 3] = (
            ct,
            -st * ca[i],
            st * sa[i],
            A[i] * ct,
        )
        Ti[..., 1, 0], Ti[..., 1, 1], Ti[..., 1, 2], Ti[..., 1, 3] = (
            st,
            ct * ca[i],
            -ct * sa[i],
            A[i] * st,
        )
        Ti[..., 2, 1], Ti[..., 2, 2], Ti[..., 2, 3] = sa[i], ca[i], D[i]
        Ti[..., 3, 3] = 1.0
        T = T @ Ti
    return T
