# Open-boundary water tunnel: steady inflow at x = xmin, outflow removal at x = xmax, past
# a cylinder of fixed particles. Horizontal: gravity off. Override with --set.
scenario: tunnel
domain: {xmin: 0.0, xmax: 2.0, ymin: 0.0, ymax: 0.5}
fluids:
  - {name: water, rho0: 1000.0}
physics: {kappa: 100.0, mu: 0.1, gravity: [0.0, 0.0]}   # c = 10 m/s: Mach 0.1 at U = 1
walls: {beta: 0.75}       # floor and ceiling
particles:
  n_particles: 2500
  max_particles: 4000     # cap on N (slots are reused as particles leave)
  h_factor: 1.3
  mass: normalize
time: {t_end: 2.0, dt: null, cfl: 0.25, save_every: 50}
tunnel:
  inflow_speed: 1.0       # m s-1
  cylinder_x: 0.6         # m
  cylinder_y: 0.25
  cylinder_r: 0.06
  fixed_spacing: 0.5      # the cylinder's fixed particles, in fluid spacings
