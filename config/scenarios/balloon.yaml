# Water balloon dropped into a pool. Two fluids: set balloon_fluid: 1 and list a second
# fluid for a heavy balloon into a light pool (see the README). Override with --set.
scenario: balloon
domain: {xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 1.0}
fluids:
  - {name: water, rho0: 1000.0}
physics: {kappa: 100.0, mu: 0.1, gravity: [0.0, -9.81]}
walls: {beta: 0.75}
particles: {n_particles: 2500, h_factor: 1.3, mass: normalize}
time: {t_end: 1.5, dt: null, cfl: 0.25, save_every: 50}
balloon:
  pool_depth: 0.3         # m
  x: 0.5                  # balloon centre (m)
  y: 0.7
  r: 0.12                 # m
  u: 0.0                  # initial velocity (m s-1)
  v: -1.0
  balloon_fluid: 0
