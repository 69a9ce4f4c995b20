# The same model as nose_gear.toml (Gordon & Merchant's example), in YAML.
# Units: inches, pounds (force), seconds, radians. Velocities are in in/s.
name: gordon-merchant-nose-gear
model:
  kind: nose-gear               # Eq. (35)-(41)
  inertia: 189.0                # I, lb s^2 in
  pivot_damping: 2268.0         # C_t, lb s in / rad
  pivot_stiffness: 2.4741e6     # k_t, lb in / rad
  tire_lateral_stiffness: 6861.4  # k_y, lb / in
  relaxation_length: 10.24      # lambda, in
  mechanical_trail: 3.0         # L_m, in
  pneumatic_trail: 5.75         # L_n, in
  contact_half_length: 6.72     # h, in
  damper_coefficient: 2268.0    # C_d, lb s^2 in / rad^2
critical_speed:
  velocity_range: [1.0, 10000.0]  # in/s
sweep:                          # `shimmy sweep`: the amplitude-vs-V curves of the paper's Fig. 4-5
  velocity: {start: 150.0, stop: 1500.0, num: 28}   # in/s; or step: ..., or a list
  damper_coefficient: [1134.0, 2268.0, 4536.0]      # C_d values (half, paper, double)
  methods: [perturbation, harmonic_balance, time_domain]
time_domain:                    # all optional
  initial_state: {theta: 1.0e-3}  # rad; or harmonic_balance to start on the predicted cycle
units:                          # labels: velocities in in/s, theta_dot rad/s, theta rad, y in,
  length: in                    # C_d in lbf in s^2/rad^2; shimmy never converts the model
  force: lbf
