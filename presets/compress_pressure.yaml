# compress_pressure: the bidisperse bed of the jamming literature prepared as it prepares beds --
# 400 frictionless disks, radii r and 1.4 r in equal numbers, drawn well mixed at random over a
# periodic x, and compressed without gravity by the top wall, a servo piston (protocol compress),
# to a pressure P = 12.5 Pa: P t / (Y* d) = 1e-4 (t = material.thickness = 1 m, Y* = Y / (2 (1 - nu^2))
# the grain-grain modulus, d = 3.6 mm the mean diameter): contacts overlap a few 1e-3 d.
# O'Hern et al. (2003): phi_J = 0.842 for this mixture, z -> 4 as P -> 0. Packed here at
# P = 12.4994 Pa (the servo's tolerance 1 %) and phi 0.840 +- 0.005 (bulk, summary.json's
# structure.phi_bulk) with z 3.95, z_m 4.12 (rattlers 4.1 %), at t = 3.30 s simulated (692 805
# steps):
#     workbench run presets/compress_pressure.yaml --no-render
# Seeds 1-4 at the default step and a quarter of it (mean +- the seeds' sd):
#     factor 1      phi_bulk 0.8406 +- 0.0026   z_m 4.08 +- 0.03   rattlers 3.7 %
#     factor 0.25   phi_bulk 0.8400 +- 0.0020   z_m 4.06 +- 0.02   rattlers 2.9 %
# phi within 0.0006 between the steps (PHYSICS.md "Dense beds": 0.005), every run packed
# (bench/results/convergence_compress_pressure.json):
#     .venv/bin/python bench/convergence.py presets/compress_pressure.yaml --seeds 1 2 3 4 \
#         --factors 1 0.25 --out bench/results/convergence_compress_pressure.json
name: compress_pressure
seed: 1
gravity: 9.81          # the energy yardstick only: the piston compresses with gravity off
container: {width: 0.07, height: 0.175, walls: [floor, top], periodic: [x]}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.0}
grains:
  - shape: disk
    count: 400
    radius: {distribution: discrete, sizes: [0.0015, 0.0021], fractions: [0.5, 0.5]}
    placement: random
    jitter: 0.0        # at rest: frictionless walls and a periodic x conserve the x momentum a jitter would give the bed
mixing: {solid_fraction: 0.35}
protocol:
  kind: compress
  compress: {pressure: 12.5, tolerance: 0.01, inertial_number: 0.02, gravity_factor: 0.0}
stop:
  max_time: 5.0
  packed: {energy_ratio: 1.0e-7, drift: 1.0e-3, window: 0.1}
measure: {every: 0.01}
render: {every: 0.05, size: [480, 720]}
