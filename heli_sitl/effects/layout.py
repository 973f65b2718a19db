"""Layout of the flat vectors of the augmented model (base model plus optional physics).

q (N_Q): parameters read by the compiled augmented model; all-neutral values leave the paper's
model unchanged. xa (N_XA): the states the effects add: four lagged servo positions, the rotor
speed ratio Omega/Omega_nom and the lagged main-rotor induced velocity [m/s].
"""

from __future__ import annotations

import numpy as np

# kernel parameters
Q_TAU_LAT, Q_TAU_LON, Q_TAU_COL, Q_TAU_PED = range(4)  # servo lag time constants [s], 0 = none
Q_K_GE = 4  # ground-effect factor of the Cheeseman-Bennett term [1], 0 = none
Q_DROOP_ON, Q_J_ROT, Q_K_GOV, Q_P_0 = 5, 6, 7, 8  # rotor speed state: flag, inertia, governor, power
Q_K_MU = 9  # flapback: TPP tilt per unit advance ratio [rad]
Q_WIND_N, Q_WIND_E, Q_WIND_D = 10, 11, 12  # steady wind, NED [m/s]
Q_TAU_LAMBDA = 13  # induced-velocity lag time constant [s], 0 = none
Q_X_CP, Q_Z_CP = 14, 15  # fuselage centre of pressure ahead of / below the CG [m]
Q_J_XZ = 16  # product of inertia [kg*m^2]
Q_CG_X, Q_CG_Y, Q_CG_Z = 17, 18, 19  # CG offset from the reference point, body [m]
N_Q = 20

# added states
XA_LAT, XA_LON, XA_COL, XA_PED, XA_OMEGA, XA_VI = range(6)
N_XA = 6

# measurement biases
B_P, B_Q, B_R, B_AX, B_AY, B_AZ = range(6)
N_BIAS = 6


def q_neutral() -> np.ndarray:
    """Kernel parameters with every effect off."""
    return np.zeros(N_Q)
