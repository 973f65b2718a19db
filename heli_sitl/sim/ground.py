"""Ground contact of the landing skids: a spring-damper with Coulomb friction at each contact point.

The ground is the plane z_n = 0 (NED, down positive). Each contact point r_i (body frame, from the
CG) that is below the plane pushes back with a normal force F_n = k d + c d_dot >= 0 (d the depth,
d_dot its rate) and rubs with a friction force of magnitude mu F_n against its horizontal velocity,
regularized to a viscous law below the slip speed v_slip (so that the vehicle can rest without
chatter). Forces and moments about the CG are returned in body axes; they enter the model as the
additional force and moment e[dX..dN] of the exogenous vector, so the accelerometer specific force
includes them (an accelerometer at rest on the ground reads -g on its z axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.model import state as S

# layout of the ground parameter vector read by the kernel
G_K, G_C, G_MU, G_V_SLIP, G_N = range(5)
G_POINTS = 5  # then n_points rows of (x, y, z)
N_CONTACT_POINTS = 5  # the four skid-tube ends and the tail-boom end (SkidConfig.points)
GP_SIZE = G_POINTS + 3 * N_CONTACT_POINTS  # length of SkidConfig.vector()


@dataclass(frozen=True)
class SkidConfig:
    """Skid geometry and contact properties (defaults: a Raptor 90 class skid, HeLion's 9.75 kg).

    ``length`` and ``width`` place the four skid-tube ends at (+-length/2, +-width/2, height) from
    the CG; ``height`` is the CG height above the skid bottom. ``stiffness`` and ``damping`` are per
    contact point. A tail-boom end point at ``tail`` (x, z) catches a tail strike.
    """

    length: float = 0.50  # [m] skid tube contact length
    width: float = 0.40  # [m] track between the skids
    height: float = 0.30  # [m] CG above the skid bottom
    tail: tuple[float, float] = (-1.10, 0.10)  # tail-rotor end of the boom (x, z) [m], body frame
    stiffness: float = 3000.0  # [N/m] per point
    damping: float = 100.0  # [N s/m] per point
    friction: float = 0.5  # Coulomb coefficient, skid on grass/concrete
    slip_speed: float = 0.05  # [m/s] regularization of the friction law
    hard_landing_speed: float = 2.0  # [m/s] touchdown sink rate reported as a hard landing

    def points(self) -> np.ndarray:
        """Contact points (n, 3) in body axes [m]."""
        a, b, h = self.length / 2, self.width / 2, self.height
        return np.array([[a, -b, h], [a, b, h], [-a, -b, h], [-a, b, h], [self.tail[0], 0.0, self.tail[1]]])

    def vector(self) -> np.ndarray:
        """The flat parameter vector of :func:`contact`."""
        pts = self.points()
        return np.concatenate(
            [[self.stiffness, self.damping, self.friction, self.slip_speed, float(len(pts))], pts.ravel()]
        )

    def rest_height(self, m: float, g: float) -> float:
        """z_n of the CG resting level on the four skid points [m] (negative: above the ground)."""
        return -(self.height - m * g / (4.0 * self.stiffness))


@kernel
def contact(x: np.ndarray, gp: np.ndarray, F: np.ndarray) -> int:
    """Body-axis contact force (F[0:3], N) and moment about the CG (F[3:6], N*m); returns the number
    of points touching the ground."""
    phi, theta, psi = x[S.PHI], x[S.THETA], x[S.PSI]
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    s_th, c_th = math.sin(theta), math.cos(theta)
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    # R_n/b (Eq 2)
    r00 = c_th * c_psi
    r01 = s_phi * s_th * c_psi - c_phi * s_psi
    r02 = c_phi * s_th * c_psi + s_phi * s_psi
    r10 = c_th * s_psi
    r11 = s_phi * s_th * s_psi + c_phi * c_psi
    r12 = c_phi * s_th * s_psi - s_phi * c_psi
    r20 = -s_th
    r21 = s_phi * c_th
    r22 = c_phi * c_th
    k, c, mu, v_slip = gp[G_K], gp[G_C], gp[G_MU], gp[G_V_SLIP]
    n = int(gp[G_N])
    for i in range(6):
        F[i] = 0.0
    touching = 0
    for i in range(n):
        px = gp[G_POINTS + 3 * i]
        py = gp[G_POINTS + 3 * i + 1]
        pz = gp[G_POINTS + 3 * i + 2]
        depth = x[S.Z_N] + r20 * px + r21 * py + r22 * pz
        if depth <= 0.0:
            continue
        # point velocity, body then NED: V_b + omega x r
        vbx = x[S.U] + x[S.Q] * pz - x[S.R] * py
        vby = x[S.V] + x[S.R] * px - x[S.P] * pz
        vbz = x[S.W] + x[S.P] * py - x[S.Q] * px
        vn = r00 * vbx + r01 * vby + r02 * vbz
        ve = r10 * vbx + r11 * vby + r12 * vbz
        vd = r20 * vbx + r21 * vby + r22 * vbz
        Fn = k * depth + c * vd
        if Fn <= 0.0:
            continue
        touching += 1
        vh = math.sqrt(vn * vn + ve * ve)
        scale = mu * Fn / (vh if vh > v_slip else v_slip)
        fn, fe, fd = -scale * vn, -scale * ve, -Fn
        # NED -> body (R^T)
        fx = r00 * fn + r10 * fe + r20 * fd
        fy = r01 * fn + r11 * fe + r21 * fd
        fz = r02 * fn + r12 * fe + r22 * fd
        F[0] += fx
        F[1] += fy
        F[2] += fz
        F[3] += py * fz - pz * fy
        F[4] += pz * fx - px * fz
        F[5] += px * fy - py * fx
    return touching
