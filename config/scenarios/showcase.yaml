# The showcase: a heavy balloon thrown into a shaken tank of light fluid, over a disc and a
# wedge standing on the floor (two fluids, obstacles, time-dependent forcing together).
scenario: balloon
domain: {xmin: 0.0, xmax: 1.5, ymin: 0.0, ymax: 1.0}
fluids:
  - {name: light, rho0: 1000.0}
  - {name: heavy, rho0: 1500.0}
physics: {kappa: 100.0, mu: 0.1, gravity: [0.0, -9.81]}
walls: {beta: 0.75}
particles: {n_particles: 3000, h_factor: 1.3, mass: normalize}
time: {t_end: 2.0, dt: null, cfl: 0.25, save_every: 50}
obstacles:
  - {type: disc, x: 0.45, y: 0.12, r: 0.07}
  - {type: polygon, points: [[1.0, 0.0], [1.3, 0.0], [1.15, 0.2]]}
forcing:
  shake_amplitude: [3.0, 0.0]   # m s-2, sideways
  shake_frequency: 0.8          # Hz (near the tank's first sloshing mode)
balloon:
  pool_depth: 0.25
  x: 0.3
  y: 0.7
  r: 0.12
  u: 1.5                        # thrown to the right
  v: -0.5
  balloon_fluid: 1
