# compress_spheroids3d: compress_spheres3d's preparation for frictionless prolate spheroids -- 200
# grains of semi-axes a = 1.2 mm, b = c = 0.6 mm (aspect 2), each 5 spheres on its axis
# (workbench.shapes3d.make_prolate: the union 0.906 of the spheroid, its end spheres of radius
# b^2 / a = 0.3 mm), mass, inertia and the volume phi counts of the target spheroid
# (shape_model: target), compressed without gravity by the lid of a box periodic in x and y to
# P = 100 Pa (P / Y* = 1.9e-5, Y softened to 1e7 Pa as compress_spheres3d).
# The box is 3 grain lengths (7.2 mm) square: the rain keeps each grain's bounding sphere (radius
# a) clear of the others, so the grains enter at a solid fraction of 0.08 in a box 90 mm tall
# (168-172 of the 200 at t = 0, the rest at the next insertions, 1 ms apart: summary.json's warning),
# and the bed packs 9.6 mm = 4 grain lengths high; the window is 1 grain length clear of the floor
# and the lid (measure.margin 1; 2 would leave no window), 2 slabs.
# The lid's speed is capped at the inertial number 0.05 against the height it has
# (protocol.compress): it slows as it closes on the bed and meets it at I = 0.05.
# Measured, seeds 1-4 (mean +- the seeds' sd; bench/results/convergence_compress_spheroids3d.json):
#     factor 1      phi_bulk 0.7471 +- 0.0051   z_m 9.09 +- 0.14   no rattlers
#     factor 0.25   phi_bulk 0.7449 +- 0.0025   z_m 9.05 +- 0.11   no rattlers
# phi 0.0022 lower at a quarter of the step, paired by seed 0.0022 +- 0.0023 (standard error;
# PHYSICS.md "Dense beds": 0.005), within the seeds' scatter; the lid ends 9.67-9.70 mm high at the
# default step and 9.66-9.75 mm at a quarter; z_m within the scatter. No contact-step was guarded.
# Each run packed by the criterion (t = 1.07-1.44 s, 0.5-2.6 M steps, 3-14 min on 2 loaded cores):
#     .venv/bin/python bench/convergence.py presets/compress_spheroids3d.yaml --seeds 1 2 3 4 \
#         --factors 1 0.25 --out bench/results/convergence_compress_spheroids3d.json
# phi counts each grain as its spheroid: the glued spheres' bumps nest into each other's grooves,
# so phi_bulk exceeds smooth spheroids' jammed ~0.70 at aspect 2 (Donev et al., Science 303 (2004)
# 990: a maximum ~0.716 near aspect 1.5, Z below the isostatic 10);
# counted as the union of its spheres (x 0.906) the bed is 0.677 (default step) and 0.675
# (a quarter). With 15 spheres a grain (--set grains.0.elements=15, the union 0.992 of the
# spheroid) the bed packs to the smooth spheroids' phi 0.7068 +- 0.0032, z_m 9.94 at the default
# step and 0.7063 +- 0.0035, z_m 9.92 at a quarter (seeds 1 2:
# bench/results/convergence_compress_spheroids3d_elements15.json, the command above with that
# --set, --seeds 1 2 and that --out).
# z_m counts grain pairs (one contact where two elements of one grain touch another).
# The lid lays the grains down: nematic P2 0.12-0.24 about a horizontal director (structure's
# nematic_order); isotropic axes of the window's ~100 grains read P2 0.08 (95 % of draws below
# 0.13).
name: compress_spheroids3d
dimension: 3
seed: 1
gravity: 9.81          # the energy yardstick only: the lid compresses with gravity off
container: {shape: box, width: 0.0072, depth: 0.0072, height: 0.09, lid: true, periodic: [x, y]}
material: {density: 2600, young: 1.0e7, poisson: 0.25, restitution: 0.2, friction: 0.0}
grains:
  - shape: prolate
    count: 200
    semi_axes: [0.0012, 0.0006]
    elements: 5
    shape_model: target
    placement: rain
    rain: {rate: 400000, every: 0.001, velocity: [0.0, 0.0, 0.0], region: [0.0, 0.0072, 0.0, 0.0072, 0.0, 0.09]}
protocol:
  kind: compress
  compress: {pressure: 100.0, tolerance: 0.01, inertial_number: 0.05, gravity_factor: 0.0}
stop:
  max_time: 4.0
  packed: {energy_ratio: 1.0e-6, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005, margin: 1.0}
