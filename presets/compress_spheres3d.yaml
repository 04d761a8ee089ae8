# compress_spheres3d: the jamming literature's 3-D bed prepared as it prepares beds -- 400
# frictionless spheres, radii r and 1.4 r in equal numbers, compressed without gravity by the
# box's lid, a servo piston (protocol compress), to a pressure P = 100 Pa: P / Y* = 1.9e-5
# (Y* = Y / (2 (1 - nu^2)) the grain-grain modulus, Y softened to 1e7 Pa for the time step):
# contacts overlap about 1e-3 d.
# O'Hern, Silbert, Liu & Nagel, PRE 68 (2003) 011306: phi_J ~ 0.64 for this mixture, z -> 6 as
# P -> 0; at a finite P a bed packs a little above phi_J, and the floor and the lid (walls both)
# loosen the layers next to them.
# The box wraps in x and y (no side walls). The spheres enter at rest at random places in the
# whole box (placement rain: all 400 in one insertion at t = 0, no jitter), so the bed has no
# momentum to keep: between a frictionless floor and lid a periodic bed keeps any it is given
# (a lattice tower's jitter), sliding along for ever.
# Packed here (seed 3, the preset's own) at P = 99.6 Pa (the servo's tolerance 1 %) and phi
# 0.644 +- 0.003 (bulk, summary.json's structure.phi_bulk, the window 5 slabs high) with z 6.08,
# z_m 6.26 (rattlers 3.6 %), at t = 1.68 s simulated (266 650 steps),
# `workbench run presets/compress_spheres3d.yaml --no-render`.
# Seeds 1-8 at the default step, a quarter of it and the 0.999 control (mean +- the seeds' sd):
#     factor 1      phi_bulk 0.6457 +- 0.0020   z_m 6.27 +- 0.07   rattlers 2.9 %
#     factor 0.25   phi_bulk 0.6445 +- 0.0027   z_m 6.24 +- 0.05   rattlers 3.5 %
#     factor 0.999  phi_bulk 0.6446 +- 0.0021   z_m 6.27 +- 0.06   rattlers 3.0 %   (the control)
# Paired by seed, a quarter of the step packs 0.0012 +- 0.0009 (standard error) looser than the
# default, the control 0.0011 +- 0.0009 (PHYSICS.md "Dense beds": 0.005); every run packed
# (bench/results/convergence_compress_spheres3d.json):
#     .venv/bin/python bench/convergence.py presets/compress_spheres3d.yaml --seeds 1 2 3 4 5 6 7 8 \
#         --factors 1 0.25 0.999 --out bench/results/convergence_compress_spheres3d.json
# The lid's speed is capped at the inertial number 0.02 against the height it has
# (protocol.compress), so it slows as it closes on the bed and meets it at I = 0.02.
name: compress_spheres3d
dimension: 3
seed: 3
gravity: 9.81          # the energy yardstick only: the lid compresses with gravity off
container: {shape: box, width: 0.015, depth: 0.015, height: 0.06, lid: true, periodic: [x, y]}
material: {density: 2600, young: 1.0e7, poisson: 0.25, restitution: 0.2, friction: 0.0}
grains:
  - shape: sphere
    count: 400
    radius: {distribution: discrete, sizes: [0.001, 0.0014], fractions: [0.5, 0.5]}
    placement: rain
    rain: {rate: 400000, every: 0.001, velocity: [0.0, 0.0, 0.0], region: [0.0, 0.015, 0.0, 0.015, 0.0, 0.06]}
protocol:
  kind: compress
  compress: {pressure: 100.0, tolerance: 0.01, inertial_number: 0.02, gravity_factor: 0.0}
stop:
  max_time: 4.0
  packed: {energy_ratio: 1.0e-6, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
