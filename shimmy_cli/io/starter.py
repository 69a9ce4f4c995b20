"""Starter configs for ``shimmy init``: the paper's example, every key explained."""

from __future__ import annotations

__all__ = ["STARTERS"]

NOSE_GEAR = """\
# A shimmy study of the pivoted nose gear of Gordon & Merchant, "An Asymptotic Method for
# Predicting Amplitudes of Nonlinear Wheel Shimmy" (J. Aircraft): their numerical example.
# Units: any consistent set; these values are the paper's inches, pounds (force), seconds and
# radians, so velocities are in in/s. Run it:  shimmy critical-speed THIS.toml
#                                               shimmy sweep THIS.toml
name = "my-nose-gear"

[units]                          # optional labels: every number shown carries its unit
length = "in"                    # the model's length unit: velocities are in in/s
force = "lbf"                    # then C_d is in lbf in s^2/rad^2 (states: rad/s, rad, in)

[model]
kind = "nose-gear"               # Eq. (35)-(41): pivoted wheel, tangent-approximation string tire
inertia = 189.0                  # I > 0, moment of inertia about the pivot (Eq. 35, M[0,0])
pivot_damping = 2268.0           # C_t >= 0, linear pivot damper (Eq. 35, M[0,1])
pivot_stiffness = 2.4741e6       # k_t > 0, pivot stiffness (Eq. 37: k_1 = k_t + k_2)
tire_lateral_stiffness = 6861.4  # k_y > 0, tire lateral stiffness (Eq. 38-39)
relaxation_length = 10.24        # lambda > 0, tire relaxation length (Eq. 35, 40)
mechanical_trail = 3.0           # L_m, mechanical trail (Eq. 38, 40, 41)
pneumatic_trail = 5.75           # L_n, pneumatic trail (Eq. 41: L_bar = L_m + L_n)
contact_half_length = 6.72       # h >= 0, half-length of the contact patch (Eq. 38-40)
damper_coefficient = 2268.0      # C_d > 0, velocity-squared damper: torque C_d sgn(theta') theta'^2

[critical_speed]                 # shimmy critical-speed: where the linear system (Eq. 14) crosses
velocity_range = [1.0, 10000.0]  # [low, high] to search, 0 <= low < high
grid_points = 2001               # velocities sampled to bracket crossings

[sweep]                          # shimmy sweep: amplitude against V (the paper's Fig. 4 and 5)
velocity = { start = 150.0, stop = 1500.0, num = 28 }   # or step = ..., a list, and unit = "kn"
damper_coefficient = [1134.0, 2268.0, 4536.0]           # C_d values (Eq. 49: amplitude ~ 1 / C_d)
methods = ["perturbation", "harmonic_balance", "time_domain"]   # and "shooting"

[time_domain]                    # all optional
initial_state = { theta = 1e-3 } # x(0), other states 0; or "harmonic_balance"
rtol = 1e-4                      # settled when the change still to come is below this
max_periods = 4000.0             # then the point is not_converged
"""

STATE_SPACE = """\
# A shimmy study of your own gear, written as the matrices of Eq. (2)-(3):
#   M x' + (K0 + V K1) x + C_d d sgn(x_m) x_m^2 = 0
# Here: the nose gear of Gordon & Merchant's example, x = (theta_dot, theta, y), Eq. (35),
# with k_1 = k_t + k_2, k_3 and k_4 from Eq. (37)-(41). Units: inches, pounds, seconds, radians.
# Replace the matrices with your own; every solver works on them unchanged.
name = "my-gear"

[units]                          # optional labels: every number shown carries its unit
length = "in"                    # the model's length unit: velocities are in in/s
states = { theta_dot = "rad/s", theta = "rad", y = "in" }   # one label per state (optional)
damper_coefficient = "lbf in s^2/rad^2"                      # C_d's label (optional)

[model]
kind = "state-space"
states = ["theta_dot", "theta", "y"]          # names of x's entries, in order
mass = [                                      # M, n x n, invertible
  [189.0, 2268.0, 0.0],                       #   I, C_t, 0
  [0.0, 0.0, 10.24],                          #   0, 0, lambda
  [0.0, 1.0, 0.0],                            #   0, 1, 0
]
stiffness = [                                 # K0, the velocity-independent stiffness
  [0.0, 2104195.4934375, -99436.6953125],     #   0, k_1, k_3
  [0.0, 0.0, 0.0],
  [-1.0, 0.0, 0.0],
]
stiffness_velocity = [                        # K1, multiplied by the taxi velocity V
  [0.0, 0.0, 0.0],
  [0.0, 13.96, 1.0],                          #   0, k_4, 1
  [0.0, 0.0, 0.0],
]
damper_state = "theta_dot"                    # x_m, the state the damper force follows
damper_vector = [1.0, 0.0, 0.0]               # d / C_d: where the damper force enters
damper_coefficient = 2268.0                   # C_d > 0
output_state = "theta"                        # headlines tables and plots; scales u (Eq. 44)

[critical_speed]
velocity_range = [1.0, 10000.0]

[sweep]
velocity = { start = 150.0, stop = 1500.0, num = 28 }
damper_coefficient = [1134.0, 2268.0, 4536.0]
methods = ["perturbation", "harmonic_balance", "time_domain"]

[time_domain]
initial_state = { theta = 1e-3 }
"""

#: ``shimmy init`` kind -> starter config text
STARTERS = {"nose-gear": NOSE_GEAR, "state-space": STATE_SPACE}
