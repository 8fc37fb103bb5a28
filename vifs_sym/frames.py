"""Rotations and ZYX Euler kinematics (work on CasADi SX/MX and on plain floats).

Frames (docs/design-notes.md): inertial z up; body x tail->head, y right->left hinge,
z ventral->dorsal.
R = Rz(yaw) Ry(pitch) Rx(roll) maps body coordinates to inertial ones. With z up and y to the
left, positive pitch (right-hand about +y) puts the nose DOWN, positive roll puts the right wing
down, positive yaw turns the nose to the left.
"""

from __future__ import annotations

import casadi as ca


def rot_x(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.blockcat([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_to_rotation(roll, pitch, yaw):
    """Body -> inertial rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def euler_rates(roll, pitch, w_b):
    """d(roll, pitch, yaw)/dt = W(roll, pitch) w_b for ZYX angles; singular at pitch = +-90 deg."""
    wx, wy, wz = w_b[0], w_b[1], w_b[2]
    sr, cr = ca.sin(roll), ca.cos(roll)
    cp, tp = ca.cos(pitch), ca.tan(pitch)
    return ca.vertcat(
        wx + (wy * sr + wz * cr) * tp,
        wy * cr - wz * sr,
        (wy * sr + wz * cr) / cp,
    )


def skew(v):
    return ca.blockcat([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
