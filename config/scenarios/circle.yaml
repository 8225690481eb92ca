# Sloshing in a circular domain of radius R_max centred at (0, 0). The box (`domain`) is
# not used: the hashing box is [-R_max, R_max]^2. Override any key with --set key=value.
scenario: circle
fluids:
  - {name: water, rho0: 1000.0}
physics: {kappa: 100.0, mu: 0.1, gravity: [0.0, -9.81]}
walls:
  beta: 0.75              # damping of the normal velocity at the circular wall
particles: {n_particles: 2500, h_factor: 1.3, mass: normalize}
time: {t_end: 2.0, dt: null, cfl: 0.25, save_every: 50}
circle:
  r_max: 0.5              # m
  fill_level: -0.1        # free surface height at x = 0 (m)
  tilt: 20.0              # degrees: the tilted surface starts the sloshing
